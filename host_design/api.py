"""The design tool as a library: :func:`design`."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from host_design.analysis.conservatism import measure
from host_design.analysis.paper import compare, is_paper_plant
from host_design.certificates.design import Designer, DesignPoint
from host_design.errors import DesignError
from host_design.numerics import named, strict
from host_design.outputs.result import Design, InitialComparison, assemble
from host_design.plant.plant import Options, Plant


def _initial(plant: Plant, dz: Designer) -> InitialComparison:
    """The search's initial point evaluated like the winner (for the report)."""
    init = dict(plant.gains.initial)
    if set(init) != set(plant.gains.params):
        return InitialComparison(init, complete=False)
    try:
        point: DesignPoint = dz.evaluate(init, coarse=False)
    except (DesignError, np.linalg.LinAlgError, ArithmeticError, RuntimeWarning) as exc:
        return InitialComparison(init, complete=True, error=str(exc))
    return InitialComparison(init, complete=True, point=point)


def design(
    plant: Plant,
    options: Options | Mapping[str, Any] | None = None,
    *,
    conservatism: bool = False,
) -> Design:
    """Design the observer for ``plant``: gains, certificates, MATIs, DISS gains.

    Runs the design procedure of the paper (docs/design.md, "Procedure"): the
    gains as given, or the deterministic search over their parametrisation;
    Conditions 1 and 2, each re-verified; Lemma `Lemma phi_s`; T*; the
    appendix constants; then everything the firmware configuration needs.

    Parameters
    ----------
    plant : Plant
        A validated plant (:meth:`Plant.from_toml`, :meth:`Plant.from_matrices`).
    options : Options or Mapping, optional
        Design options replacing the plant's own (an :class:`Options`, or a
        ``[design]`` table validated as in a plant file).
    conservatism : bool
        Also measure the conservatism of the certified boxes (periodic-sampling
        region by exact monodromy, box edges, falsification of the direct boxes;
        docs/theory.md A18-A19): design.json ``conservatism``, report.md's "Measured
        conservatism" and conservatism.png. Costs about 1 s on the paper design and
        5-10 s on multinode; the command line does it unless ``--no-conservatism``.

    Returns
    -------
    Design
        The frozen result; ``design.to_json()``, ``design.report_md()``,
        ``design.firmware_sources()`` render it, ``design.write(out)`` writes all
        output files.

    Raises
    ------
    PlantFileError
        An invalid option, or a design the firmware cannot represent (naming the
        plant-file field, e.g. ``epsilon``).
    InfeasibleError
        A condition of the paper has no solution (naming the condition).
    SolverError, CertificateError
        The SDP solvers failed, or a result failed its re-verification.
    NumericalError
        A computation overflowed or did not converge (naming what it depends on).
        Numerical warnings are errors, as on the command line.
    DesignError
        Any other refusal (the base class of all of the above).

    Examples
    --------
    >>> from host_design import Plant, design
    >>> p = Plant.from_matrices(
    ...     epsilon=0.01, A11=[[-1.0]], A12=[[0.5]], A21=[[0.2]], A22=[[-2.0]],
    ...     B1=[[1.0]], B2=[[0.0]], C1s=[[1.0]], C2s=[[0.0]], C2f=[[1.0]],
    ...     gains={"L1s": [[1.0]], "L1f": [[0.0]], "L2s": [[0.0]], "L2f": [[0.0]]},
    ...     tau_mati_s=0.05)
    >>> d = design(p)
    >>> d.eps_certified, d.firmware.mati_us[0]
    (True, 50000)
    """
    return _design_and_search(plant, options, conservatism=conservatism)[0]


def _design_and_search(
    plant: Plant,
    options: Options | Mapping[str, Any] | None = None,
    *,
    conservatism: bool = False,
) -> tuple[Design, Designer, DesignPoint]:
    """:func:`design`, and the search's own objects it was assembled from (the
    :class:`~host_design.certificates.design.Designer` and its winning point), for the tests of the
    search that would otherwise run it a second time."""
    if options is not None:
        opts = options if isinstance(options, Options) else Options.from_table(options)
        plant = replace(plant, options=opts)
    with strict():
        with named("design (Conditions 1 and 2, Lemma phi_s, appendix constants)"):
            dz = Designer(plant)
            point = dz.run()
        with named("design (derived quantities)"):
            result = assemble(plant, dz.ps, dz.pf, point)
        if conservatism:
            with named("design (measured conservatism)"):
                result = replace(result, measured=measure(plant, dz.ps, dz.pf, point))
        if is_paper_plant(plant):
            with named("design (comparison with the paper)"):
                paper = compare(
                    result.plant,
                    result.slow_protocol,
                    result.fast_protocol,
                    result.json_document(),
                    result.fast.P,
                    result.matrices,
                )
                result = replace(result, paper=paper)
            if plant.gains.mode == "search":
                result = replace(result, initial=_initial(plant, dz))
    return result, dz, point
