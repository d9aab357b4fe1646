"""Command line: ``python -m host_design design <plant.toml> --out <dir>``."""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.integrate import IntegrationWarning

from host_design.design import Designer
from host_design.errors import DesignError
from host_design.output import render_outputs, write_files
from host_design.plant import load_plant


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"host_design: error: {message} (see --help)\n")
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="python -m host_design",
        description="Observer design for singularly perturbed networked plants: certified "
        "gains, MATI bounds, DISS gains and the firmware configuration.",
    )
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    d = sub.add_parser(
        "design",
        help="design from a plant file",
        description="Read a plant file (TOML, see docs/design.md) and write design.json, "
        "report.md and firmware/spo_design.{h,c} into --out.",
    )
    d.add_argument("plant", type=Path, help="plant file (TOML)")
    d.add_argument("--out", type=Path, required=True, help="output directory (created)")
    d.add_argument("--quiet", action="store_true", help="print nothing on success")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            # An overflow or invalid value anywhere means a number in the outputs cannot be
            # trusted: make it an error (one line, exit 2) instead of a printed warning.
            warnings.simplefilter("error", RuntimeWarning)
            warnings.simplefilter("error", IntegrationWarning)
            plant = load_plant(args.plant)
            dz = Designer(plant)
            point = dz.run()
            files = render_outputs(plant, dz, point)
        out: Path = args.out
        if out.exists() and not out.is_dir():
            raise DesignError(f"--out {out}: exists and is not a directory")
        # everything is computed: only now touch the output directory
        doc = write_files(files, out)
    except DesignError as exc:
        msg = " ".join(str(exc).split())  # one line, whatever a solver put in its message
        sys.stderr.write(f"host_design: error: {msg}\n")
        return 2
    except OSError as exc:
        what = exc.strerror or str(exc)
        sys.stderr.write(f"host_design: error: --out {exc.filename or args.out}: {what}\n")
        return 2
    except (np.linalg.LinAlgError, ArithmeticError, ValueError, Warning) as exc:
        # Numerical failures on legal but degenerate data (singular blocks, overflow).
        msg = " ".join(str(exc).split())
        sys.stderr.write(f"host_design: error: numerical failure: {type(exc).__name__}: {msg}\n")
        return 2
    if not args.quiet:
        mt = doc["mati"]
        flag = "certified" if doc["eps_certified"] else "NOT CERTIFIED (eps > eps*)"
        print(
            f"{plant.name}: gamma_s={doc['lmi']['gamma_s']:.4g} gamma_f={doc['lmi']['gamma_f']:.4g}"
            f" T_s={mt['T_s']:.4g}s T*={mt['T_star']:.4g} eps*={mt['eps_star']:.3g} "
            f"eps={plant.epsilon:g} {flag}; wrote {args.out} "
            f"({time.perf_counter() - t0:.2f} s)"
        )
    return 0
