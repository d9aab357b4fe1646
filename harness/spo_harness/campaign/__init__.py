"""Campaigns: thousands of firmware-in-the-loop runs on Dask (docs/harness.md, "Campaigns").

In pipeline order: file.py reads the campaign file, designs.py makes and builds the
designs it needs, tasks.py expands its axes into runs and tasks, run.py runs one task
with the harness, engine.py runs the tasks on Dask, store.py keeps the results,
report.py writes the figures and summary.md, adversarial.py searches for the worst
transmission schedule instead; cli.py is ``spo-campaign`` (``python -m
spo_harness.campaign``, :func:`main`) and bench.py the scaling benchmark.
"""

from __future__ import annotations


def main(argv: list[str] | None = None) -> int:
    """``spo-campaign``: :func:`spo_harness.campaign.cli.main` (imported on first use)."""
    from spo_harness.campaign.cli import main as cli_main

    return cli_main(argv)
