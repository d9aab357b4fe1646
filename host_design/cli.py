"""Command line: ``spo-design design <plant.toml> --out <dir>`` (also ``python -m host_design``).

A thin layer over the library (:func:`host_design.design`): the same validation,
the same numerical policy; an error is one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from host_design.errors import DesignError
from host_design.outputs.files import check_out
from host_design.plant.plant import Options, Plant, load_plant

if TYPE_CHECKING:
    from host_design.outputs.result import Design

# The top-level entries of a design's output directory (Design.files()); the figure
# only when the conservatism is measured. An existing --out may hold these and nothing
# else, which is checked before the design is computed.
_OUTPUT_ENTRIES = ("design.json", "report.md", "firmware", "harness")
_FIGURE_ENTRY = "conservatism.png"


def design(
    plant: Plant,
    options: Options | Mapping[str, Any] | None = None,
    *,
    conservatism: bool = False,
) -> Design:
    """:func:`host_design.design`, imported on the first call: ``--help`` and the refusal
    of a plant file or of --out load neither the solvers nor the search."""
    from host_design.api import design as design_

    return design_(plant, options, conservatism=conservatism)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"host_design: error: {_one_line(message)} (see --help)\n")
        raise SystemExit(2)


def _one_line(msg: str) -> str:
    """One printable line, whatever a solver or a file name put in the message."""
    text = " ".join(msg.split())
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="spo-design",
        description="Observer design for singularly perturbed networked plants: certified "
        "gains, MATI bounds, DISS gains and the firmware configuration.",
    )
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    d = sub.add_parser(
        "design",
        help="design from a plant file",
        description="Read a plant file (TOML, see docs/design.md) and write design.json, "
        "report.md, firmware/spo_design.{h,c} and harness/spo_model.h into --out, which is "
        "created or replaced as a whole (atomically; nothing is written on an error).",
    )
    d.add_argument("plant", type=Path, help="plant file (TOML)")
    d.add_argument("--out", required=True, help="output directory (created or replaced)")
    d.add_argument("--quiet", action="store_true", help="print nothing on success")
    d.add_argument(
        "--no-conservatism",
        action="store_true",
        help="skip the measured conservatism (periodic-sampling region, falsification, "
        "conservatism.png)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit code (0, 2 on any error, 130 on Ctrl-C)."""
    args = _parser().parse_args(argv)
    t0 = time.perf_counter()
    try:
        if args.out == "":
            raise DesignError("--out: must be a non-empty path")
        plant = load_plant(args.plant)
        conservatism = not args.no_conservatism
        # refused now rather than after the design's seconds of work (write checks again)
        check_out(args.out, _OUTPUT_ENTRIES + ((_FIGURE_ENTRY,) if conservatism else ()))
        result = design(plant, conservatism=conservatism)
        result.write(args.out)  # everything is computed: only now touch the output directory
    except DesignError as exc:
        sys.stderr.write(f"host_design: error: {_one_line(str(exc))}\n")
        return 2
    except KeyboardInterrupt:
        # the output directory is replaced only as a whole, once everything is
        # computed (files.write_tree): an interrupted design leaves it as it was
        sys.stderr.write("host_design: interrupted\n")
        return 130
    if not args.quiet:
        iss = result.issued
        sp = result.certificates["singular_perturbation"]
        if iss.certified:
            flag = (
                f"certified by {iss.method} at eps={plant.epsilon:g}: tau_mati_s="
                f"{iss.tau_mati_s:.4g}s tau_mati_f={iss.tau_mati_f:.4g}s"
            )
        else:
            flag = f"NOT CERTIFIED at eps={plant.epsilon:g} (see report.md)"
        print(
            f"{plant.name}: {flag}; repaired chain eps*={sp.eps_star:.3g}, paper chain "
            f"eps*={result.appendix.eps_star:.3g}; wrote {args.out} "
            f"({time.perf_counter() - t0:.2f} s)"
        )
    return 0
