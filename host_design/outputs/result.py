"""The result of a design: one frozen :class:`Design` carrying every derived quantity.

A Design is made by :func:`host_design.design` and renders itself without the
search machinery that made it: :meth:`Design.to_json` (design.json),
:meth:`Design.report_md` (report.md), :meth:`Design.firmware_sources`
(spo_design.{h,c}), :meth:`Design.harness_sources` (the harness's model
header) and :meth:`Design.write` (all of them into a directory, atomically).

Everything a rendering prints is computed here, once, when the design is
assembled (:func:`assemble`): the MATIs of the issued certificate, the Euler
step, the firmware's flow (Euler, or the exact flow's tables and their
quantisation figures), its microsecond timing, the fixed-point format. The
rendering modules (output.py, codegen.py, modelgen.py) only format.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from host_design.certificates.appendix import Appendix
from host_design.certificates.chain import ChainCertificate
from host_design.certificates.direct import DirectCertificate
from host_design.certificates.lmi import LMIResult
from host_design.certificates.matrices import ErrorMatrices
from host_design.certificates.protocol import ProtocolConstants
from host_design.certificates.timing import fall_time
from host_design.errors import DesignError, NumericalError, PlantFileError
from host_design.outputs.codegen import (
    FixedFormat,
    FlowConfig,
    config_arrays,
    exact_step_us,
    firmware_flow,
    fixed_format,
)
from host_design.plant.limits import CLOCK_US_MAX
from host_design.plant.plant import FIRMWARE, Plant

if TYPE_CHECKING:
    from host_design.analysis.conservatism import Measured
    from host_design.analysis.paper import PaperComparison
    from host_design.certificates.certify import IssuedCertificate
    from host_design.certificates.design import DesignPoint

# The methods whose certificates a design carries (design.json ``certificates``):
# the direct certificate at the reference / required MATI pair and at its largest MATIs
# (docs/theory.md A12-A14), the repaired singular-perturbation chain (A15) and the
# paper's own chain made sound (A5-A10), kept for comparison.
DIRECT = "direct"
DIRECT_MAX = "direct_max"
SINGULAR_PERTURBATION = "singular_perturbation"
PAPER_CHAIN = "paper_chain"
METHOD_KEYS = (DIRECT, DIRECT_MAX, SINGULAR_PERTURBATION, PAPER_CHAIN)
NO_METHOD = "none"  # the issued method when nothing certifies the plant's epsilon


@dataclass(frozen=True)
class Certificate:
    """What one certificate method guarantees for a design at the plant's epsilon.

    Attributes
    ----------
    method : str
        One of :data:`METHOD_KEYS`, or :data:`NO_METHOD` (nothing certifies).
    eps : float
        The plant's epsilon.
    certified : bool
        Whether the method certifies the plant's epsilon; when False the numbers
        below are what it computed (NaN when it computed nothing) and ``reason`` says
        which inequality fails.
    eps_star : float
        Largest epsilon a chain certifies (NaN for the direct method, which is
        computed at the plant's epsilon only).
    tau_mati_s, tau_mati_f, tau_mati_u : float
        MATIs of the slow, fast and input channels the bound holds for, seconds.
    k, rate, gamma_v1, gamma_v2, gamma_udot : float
        |xi(t)|_E <= k |xi(0)|_E exp(-rate t) + gamma_v1 |v1| + gamma_v2 |v2|
        + gamma_udot |u_dot| of `eqn: DISS` (the paper's norm, sup norms).
    assumes_v2_zero : bool
        The bound is derived for v2 = 0 only (the chains with L2f != 0, theory.md A10).
    reason : str
        Why the method does not certify ("" when it does).
    constants : Mapping[str, float]
        The method's own numbers and verification margins (design.json
        ``certificates.<method>``; keys: host_design.outputs.schema.METHOD_CONSTANTS).
    """

    method: str
    eps: float
    certified: bool
    eps_star: float
    tau_mati_s: float
    tau_mati_f: float
    tau_mati_u: float
    k: float
    rate: float
    gamma_v1: float
    gamma_v2: float
    gamma_udot: float
    assumes_v2_zero: bool
    reason: str
    constants: Mapping[str, float]


@dataclass(frozen=True)
class Timing:
    """The network timing the design is for, seconds (design.json ``timing``)."""

    tau_mati_s: float
    tau_miati_s: float
    tau_mati_f: float
    tau_miati_f: float  # a * tau_mati_f
    tau_mati_u: float  # the input is sent with every slow transmission
    a: float
    input_with_slow: bool = True


@dataclass(frozen=True)
class EulerStep:
    """Stability of the firmware's Euler flow (design.json ``euler``)."""

    max_stable_step_s: float
    recommended_step_s: float


@dataclass(frozen=True)
class FirmwareTiming:
    """``max_step_us`` and ``mati_us`` of spo_config_t, as the firmware accepts them."""

    max_step_us: int
    mati_us: tuple[int, int, int]  # slow, fast, input


@dataclass(frozen=True)
class Search:
    """How the design point was found (design.json ``search``)."""

    evaluations: int
    objective: str
    score: float


@dataclass(frozen=True)
class InitialComparison:
    """The synthesis against the search's initial point (the paper's gains).

    ``point`` is None when the initial point has no certified design; ``error``
    then says why. ``complete`` is False when the plant file gives no complete
    initial point.
    """

    initial: Mapping[str, float]
    complete: bool
    point: DesignPoint | None = None
    error: str = ""


@dataclass(frozen=True)
class Design:
    """A certified observer design and everything derived from it.

    Made by :func:`host_design.design`; frozen (its arrays are read-only).

    Attributes
    ----------
    plant : Plant
        The plant it was designed for.
    slow_protocol, fast_protocol : ProtocolConstants
        Constants of `Assumption UGES protocol` for each channel.
    params : Mapping[str, float]
        Values of the gain parameters (search mode; empty for given gains).
    gains : Mapping[str, numpy.ndarray]
        L1s, L1f, L2s, L2f of `eqn: observer`.
    matrices : ErrorMatrices
        The error-coordinate matrices for these gains (H-bar, A^r, A^s, ...).
    slow, fast : LMIResult
        Certified solutions of Condition 2 (`eqn: LMI reduced`) and Condition 1
        (`eqn: LMI BL`).
    T_s : float
        T(L_s, gamma_s, lambda_s) of `eqn: function T - Observer`.
    lambda_s_star, eta_s : float
        Lemma `Lemma phi_s`: lambda_s* and the eta_s that makes phi_s fall from
        1/lambda_s* to lambda_s* in exactly tau_mati_s.
    fall_time : float
        That fall time, recomputed (its residual against tau_mati_s is reported).
    lambda_f_star, T_star : float
        lambda_f* and T* = T(L_f, gamma_f, lambda_f*).
    certificates : Mapping[str, Certificate]
        The certificate of each method of :data:`METHOD_KEYS`, by method name.
    issued : IssuedCertificate
        The certificate issued (certify.issued_certificate: ``design.method`` and the
        objective decide); its method is ``none`` when nothing certifies.
    timing : Timing
        The network timing of the issued certificate (the requested MATIs when
        nothing certifies: docs/design.md, "The issued certificate").
    euler : EulerStep
        Largest stable and recommended Euler step.
    firmware : FirmwareTiming
        The configuration's step and MATIs in microseconds.
    flow : FlowConfig
        The firmware's flow between receptions (the plant's ``firmware.flow``):
        its step and, for the exact flow, the tables and their quantisation error.
    config : Mapping[str, numpy.ndarray]
        The coefficient arrays of spo_config_t (fast rows divided by epsilon).
    fixed : FixedFormat
        The fixed-point formats of the configuration.
    a11f_max_real_eig : float
        Largest real part of an eigenvalue of A11^f (< 0: Condition 1 is meaningful).
    search : Search
        Evaluations, objective and score of the design point.
    paper : PaperComparison or None
        The comparison with Section 6 (the paper's plant only).
    initial : InitialComparison or None
        Synthesis against its initial point (the paper's plant in search mode only).
    measured : Measured or None
        The measured conservatism (periodic-sampling region, box edges, falsification;
        None when not asked for: ``design(..., conservatism=True)``).
    """

    plant: Plant
    slow_protocol: ProtocolConstants
    fast_protocol: ProtocolConstants
    params: Mapping[str, float]
    gains: Mapping[str, np.ndarray]
    matrices: ErrorMatrices
    slow: LMIResult
    fast: LMIResult
    T_s: float
    lambda_s_star: float
    eta_s: float
    fall_time: float
    lambda_f_star: float
    T_star: float
    appendix: Appendix
    certificates: Mapping[str, Certificate]
    issued: IssuedCertificate
    timing: Timing
    euler: EulerStep
    firmware: FirmwareTiming
    flow: FlowConfig
    config: Mapping[str, np.ndarray]
    fixed: FixedFormat
    a11f_max_real_eig: float
    search: Search
    paper: PaperComparison | None = None
    initial: InitialComparison | None = None
    measured: Measured | None = None
    _cache: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def method(self) -> str:
        """The method whose certificate is issued (``none`` when nothing certifies)."""
        return self.issued.method

    @property
    def certificate(self) -> Certificate:
        """The issued certificate's numbers (``certificates[method]``); when nothing
        certifies, a :data:`NO_METHOD` certificate of NaNs whose reason says why."""
        if self.issued.method in self.certificates:
            return self.certificates[self.issued.method]
        nan = math.nan
        return Certificate(
            NO_METHOD, self.plant.epsilon, False, nan, nan, nan, nan, nan, nan, nan, nan, nan,
            False, self.issued.reason, {},
        )  # fmt: skip

    @property
    def eps_certified(self) -> bool:
        """Whether the issued certificate holds for the plant's epsilon."""
        return self.certificate.certified

    def json_document(self) -> dict[str, Any]:
        """design.json as a dict (arrays as lists of rows, non-finite numbers as None)."""
        from host_design.outputs.output import design_document

        return design_document(self)

    def to_json(self) -> str:
        """The text of design.json (docs/design.md; read back by host_design.outputs.schema)."""
        if "json" not in self._cache:
            from host_design.outputs.output import design_json

            self._cache["json"] = design_json(self)
        text: str = self._cache["json"]
        return text

    def json_sha256(self) -> str:
        """SHA-256 (hex) of :meth:`to_json`'s bytes: ties the generated sources to it."""
        if "sha256" not in self._cache:
            self._cache["sha256"] = hashlib.sha256(self.to_json().encode("utf-8")).hexdigest()
        digest: str = self._cache["sha256"]
        return digest

    def report_md(self) -> str:
        """The text of report.md."""
        from host_design.outputs.output import report_md

        return report_md(self)

    def firmware_sources(self) -> dict[str, str]:
        """The firmware configuration: ``{"spo_design.h": ..., "spo_design.c": ...}``."""
        from host_design.outputs.output import firmware_sources

        return firmware_sources(self)

    def harness_sources(self) -> dict[str, str]:
        """The harness's compiled-in model of the design: ``{"spo_model.h": ...}``."""
        from host_design.outputs.modelgen import harness_sources

        return harness_sources(self)

    def files(self) -> dict[str, bytes]:
        """Every output file, relative path -> bytes (what :meth:`write` writes)."""
        files = {"design.json": self.to_json().encode("utf-8")}
        files |= {f"firmware/{k}": v.encode("utf-8") for k, v in self.firmware_sources().items()}
        files |= {f"harness/{k}": v.encode("utf-8") for k, v in self.harness_sources().items()}
        files["report.md"] = self.report_md().encode("utf-8")
        if self.measured is not None:
            from host_design.analysis.conservatism import FIGURE_NAME, figure_png

            files[FIGURE_NAME] = figure_png(
                self.measured.conservatism, f"{self.plant.name}: certified boxes of MATIs"
            )
        return files

    def write(self, out: str | os.PathLike[str]) -> None:
        """Write :meth:`files` into the directory ``out``, atomically.

        The files are written into a fresh directory beside ``out`` and renamed
        into place (host_design.outputs.files.write_tree): a failure at any point leaves an
        existing ``out`` exactly as it was, and no symbolic link inside it is
        followed.

        Raises
        ------
        OutputError
            If ``out`` is empty, not a directory, holds files the design tool did
            not write, or cannot be written.
        """
        from host_design.outputs.files import write_tree

        write_tree(self.files(), out)


def euler_steps(plant: Plant, tau_miati_f: float) -> EulerStep:
    """Largest stable Euler step of the flow matrix and the recommended step.

    M = [[A11, A12], [A21/eps, A22/eps]]; for a mode mu with Re mu < 0,
    |1 + h mu| <= 1 iff h <= -2 Re(mu)/|mu|^2. Modes with Re mu >= 0 are not
    made stable by any step and are left out. Recommended: min(h_max/10,
    tau_miati_f/2).
    """
    m, e = plant.mats, plant.epsilon
    flow = np.block([[m["A11"], m["A12"]], [m["A21"] / e, m["A22"] / e]])
    eig = np.linalg.eigvals(flow)
    stable = [mu for mu in eig if mu.real < 0.0]
    # -2 Re(mu) / |mu| / |mu|: |mu|^2 would overflow for a tiny epsilon
    h_max = min((-2.0 * mu.real / abs(mu) / abs(mu) for mu in stable), default=math.inf)
    rec = min(h_max / 10.0, tau_miati_f / 2.0)
    return EulerStep(float(h_max), float(rec))


def firmware_timing(
    timing: Timing, euler: EulerStep, eps: float | None = None, step_us: int | None = None
) -> FirmwareTiming:
    """max_step_us and mati_us of spo_config_t, checked against what the firmware accepts.

    The firmware counts microseconds in uint32 and rejects max_step_us outside
    1..SPO_MAX_STEP_LIMIT_US (spo.h) and a zero MATI. A recommended step above the
    limit is lowered to it (a smaller Euler step stays stable); a step or a MATI
    below 1 us cannot be represented and is an error rather than a silently
    rounded (unstable, or rejected) configuration. ``step_us`` replaces the Euler
    step: the exact flow's full step (codegen.exact_step_us, already within the
    limit), whose accuracy does not depend on the Euler stability of the plant.
    """
    mati: list[int] = []
    for key in ("tau_mati_s", "tau_mati_f", "tau_mati_u"):
        value = getattr(timing, key)
        us = math.floor(value * 1e6)
        if us < 1:
            what = f"timing.{key} = {value:.3g} s"
            if key == "tau_mati_f" and eps is not None:
                what = f"timing.tau_mati_f = epsilon·T* = {value:.3g} s (epsilon = {eps:g})"
            raise DesignError(
                f"{what} is below the firmware's 1 us timer resolution (raise epsilon or the MATI)"
            )
        if us > CLOCK_US_MAX:
            raise DesignError(
                f"timing.{key} = {value:.6g} s exceeds the firmware's uint32 microsecond "
                f"counter ({CLOCK_US_MAX} us)"
            )
        mati.append(us)
    if step_us is not None:
        return FirmwareTiming(step_us, (mati[0], mati[1], mati[2]))
    step = euler.recommended_step_s
    limit = FIRMWARE.max_step_us
    step_us = math.floor(step * 1e6) if math.isfinite(step) else limit
    if step_us < 1:
        raise DesignError(
            f"euler.recommended_step_s = {step:.3g} s is below the firmware's 1 us step "
            f"(largest stable Euler step {euler.max_stable_step_s:.3g} s): the plant is too "
            "stiff or tau_miati_f too short for the firmware's Euler flow"
        )
    return FirmwareTiming(min(step_us, limit), (mati[0], mati[1], mati[2]))


def _config(
    plant: Plant, gains: Mapping[str, np.ndarray]
) -> tuple[dict[str, np.ndarray], FixedFormat]:
    """The configuration arrays and their fixed-point format; a coefficient the
    configuration cannot hold is an error naming the plant-file field it comes from."""
    eps = plant.epsilon
    with np.errstate(over="ignore"):
        arrays = config_arrays(plant, dict(gains))
    biggest = max(arrays, key=lambda k: float(np.max(np.abs(arrays[k]))))
    magnitude = float(np.max(np.abs(arrays[biggest])))
    source = biggest.removesuffix("_e")
    try:
        if not math.isfinite(magnitude):
            raise DesignError("it overflows a double")
        fmt = fixed_format(plant, arrays)
    except DesignError as exc:
        if biggest.endswith("_e"):
            raise PlantFileError(
                "epsilon",
                f"{eps:g} is too small: the fast rows are stored divided by epsilon and "
                f"{source}/epsilon reaches {magnitude:.3g} ({exc}; raise epsilon or scale "
                "the model)",
            ) from None
        where = source if source in plant.mats else f"gains.{source}"
        raise PlantFileError(where, f"entry {magnitude:g} ({exc}; scale the model)") from None
    return arrays, fmt


def _readonly(obj: Any) -> None:
    """Make the arrays of a result record (and of dicts in it) read-only."""
    values = obj.values() if isinstance(obj, dict) else vars(obj).values()
    for v in values:
        if isinstance(v, np.ndarray):
            v.setflags(write=False)


def assemble(
    plant: Plant,
    slow_protocol: ProtocolConstants,
    fast_protocol: ProtocolConstants,
    point: DesignPoint,
) -> Design:
    """The :class:`Design` of one certified design point (every derived quantity).

    Raises
    ------
    PlantFileError, DesignError
        When the design cannot be represented by the firmware, naming the field.
    NumericalError
        When a derived quantity is not a finite number, naming its cause.
    """
    from host_design.certificates.certify import issued_certificate

    eps = plant.epsilon
    certs = certificates_of(plant, point)
    issued = issued_certificate(plant, point)
    if issued.certified:
        tau_s, tau_f, tau_u = issued.tau_mati_s, issued.tau_mati_f, issued.tau_mati_u
    else:
        # nothing certifies: the firmware's MATI flags use the requested MATIs
        # (design.required_mati, else tau_mati_s and eps T* of Condition 1)
        tau_s, tau_f = requested_mati(plant, point)
        tau_u = tau_s
    timing = Timing(
        tau_mati_s=tau_s,
        tau_miati_s=min(plant.tau_miati_s, tau_s),
        tau_mati_f=tau_f,
        tau_miati_f=plant.a_fast * tau_f,
        tau_mati_u=tau_u,
        a=plant.a_fast,
    )
    arrays, fmt = _config(plant, point.gains)
    try:
        with np.errstate(over="raise", invalid="raise", divide="raise"):
            euler = euler_steps(plant, timing.tau_miati_f)
    except (FloatingPointError, np.linalg.LinAlgError) as exc:
        raise NumericalError(
            "epsilon",
            f"{eps:g}: the Euler step of the flow matrix (fast rows divided by epsilon) "
            f"cannot be computed ({exc})",
        ) from None
    fw = firmware_timing(timing, euler, eps, exact_step_us(plant, timing.tau_miati_f))
    flow = firmware_flow(plant, arrays, fw.max_step_us)
    em = point.em
    for record in (em, point.slow, point.fast):
        _readonly(record)
    _readonly(point.gains)
    _readonly(arrays)
    return Design(
        plant=plant,
        slow_protocol=slow_protocol,
        fast_protocol=fast_protocol,
        params=dict(point.params),
        gains=point.gains,
        matrices=em,
        slow=point.slow,
        fast=point.fast,
        T_s=point.T_s,
        lambda_s_star=point.lambda_s_star,
        eta_s=point.eta_s,
        fall_time=fall_time(em.L_s, point.slow.gamma, point.lambda_s_star, point.eta_s),
        lambda_f_star=point.lambda_f_star,
        T_star=point.T_star,
        appendix=point.app,
        certificates=certs,
        issued=issued,
        timing=timing,
        euler=euler,
        firmware=fw,
        flow=flow,
        config=arrays,
        fixed=fmt,
        a11f_max_real_eig=float(np.max(np.linalg.eigvals(em.A11f).real)),
        search=Search(point.evaluations, plant.options.objective, point.score),
    )


def requested_mati(plant: Plant, point: DesignPoint) -> tuple[float, float]:
    """The MATI pair the plant file asks for: ``design.required_mati``, else
    (timing.tau_mati_s, eps T*) with T* of Condition 1 (the reference pair, A16)."""
    req = plant.options.required_mati
    if req is not None:
        return float(req[0]), float(req[1])
    return plant.tau_mati_s, plant.epsilon * point.T_star


def _direct_cert(method: str, eps: float, c: DirectCertificate | None, why: str) -> Certificate:
    from host_design.outputs.schema import METHOD_CONSTANTS

    nan = math.nan
    if c is None:
        consts = {k: nan for k in METHOD_CONSTANTS[method]}
        return Certificate(
            method, eps, False, nan, nan, nan, nan, nan, nan, nan, nan, nan, False,
            why or "not computed", consts,
        )  # fmt: skip
    consts = {k: float(getattr(c, k)) for k in METHOD_CONSTANTS[method]
              if k not in ("ref_s", "ref_f")}  # fmt: skip
    consts["ref_s"], consts["ref_f"] = float(c.ref[0]), float(c.ref[1])
    d = c.diss
    return Certificate(
        method, eps, True, nan, c.tau_mati_s, c.tau_mati_f, c.tau_mati_u, d.k, d.rate,
        d.gamma_v1, d.gamma_v2, d.gamma_udot, False, "",
        {k: consts[k] for k in METHOD_CONSTANTS[method]},
    )  # fmt: skip


def _chain_cert(plant: Plant, c: ChainCertificate | None, why: str, l2f_zero: bool) -> Certificate:
    from host_design.outputs.schema import METHOD_CONSTANTS

    nan, eps = math.nan, plant.epsilon
    keys = METHOD_CONSTANTS[SINGULAR_PERTURBATION]
    if c is None:
        return Certificate(
            SINGULAR_PERTURBATION, eps, False, nan, nan, nan, nan, nan, nan, nan, nan, nan,
            not l2f_zero, why or "not computed", {k: nan for k in keys},
        )  # fmt: skip
    diss = c.diss
    vals: dict[str, float] = {k: float(getattr(c, k)) for k in keys if hasattr(c, k)}
    vals["mu"] = diss.mu if diss is not None else nan
    vals["eps_star_mu"] = diss.eps_star_mu if diss is not None else nan
    ok = bool(c.certified and diss is not None)
    reason = (
        ""
        if ok
        else (
            why
            or f"epsilon = {eps:g} exceeds the repaired chain's eps* = {c.eps_star:.4g} "
            "(theory.md A15)"
        )
    )
    return Certificate(
        SINGULAR_PERTURBATION, eps, ok, c.eps_star, c.tau_mati_s, c.tau_mati_f, c.tau_mati_s,
        diss.k if diss else nan, diss.rate if diss else nan,
        diss.gamma_v1 if diss else nan, diss.gamma_v2 if diss else nan,
        diss.gamma_udot if diss else nan, not l2f_zero, reason, {k: vals[k] for k in keys},
    )  # fmt: skip


def _paper_cert(plant: Plant, point: DesignPoint, l2f_zero: bool) -> Certificate:
    app, eps = point.app, plant.epsilon
    ok = bool(eps <= app.eps_star)
    reason = (
        ""
        if ok
        else (
            f"epsilon = {eps:g} exceeds the paper's chain eps* = {app.eps_star:.4g} "
            "(`eqn: d - Observer` caps d, theory.md A9)"
        )
    )
    return Certificate(
        PAPER_CHAIN, eps, ok, app.eps_star, plant.tau_mati_s, eps * point.T_star,
        plant.tau_mati_s, app.k, app.rate, app.gamma_v1, app.gamma_v2, app.gamma_udot,
        not l2f_zero, reason, {"k_sharp": app.k_sharp, "rate_sharp": app.rate_sharp},
    )  # fmt: skip


def certificates_of(plant: Plant, point: DesignPoint) -> dict[str, Certificate]:
    """The certificate of every method of :data:`METHOD_KEYS` for a certified point."""
    l2f_zero = bool(np.all(point.gains["L2f"] == 0.0))
    why = point.refusals
    eps = plant.epsilon
    return {
        DIRECT: _direct_cert(DIRECT, eps, point.direct, why.get(DIRECT, "")),
        DIRECT_MAX: _direct_cert(DIRECT_MAX, eps, point.direct_max, why.get(DIRECT_MAX, "")),
        SINGULAR_PERTURBATION: _chain_cert(
            plant, point.chain, why.get(SINGULAR_PERTURBATION, ""), l2f_zero
        ),
        PAPER_CHAIN: _paper_cert(plant, point, l2f_zero),
    }
