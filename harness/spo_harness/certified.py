"""Which runs the theorem covers, and how close each came to the bound of `eqn: DISS`.

A design's issued certificate (design.json `certificate`, `eps_certified`,
`timing`, `diss`: the method that issued it, the MATIs it certifies at the
plant's epsilon and its DISS constants) holds for the protocols it was computed
for and the network of the paper's model (docs/design.md, "For simulators"). A
run is *covered* when its design is certified and its case keeps to that model,
within the certified MATIs; only then must |xi|_E <= diss_bound hold.
trace.csv records both sides at every recording instant (`xi_norm`,
`diss_bound`, computed by the monitor from design.json's `diss` constants).
"""

from __future__ import annotations

import json
import math
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from host_design.errors import DesignJsonError
from host_design.outputs.schema import read_design_json

from .paths import HarnessToolError
from .trace import Run

# Network options outside the paper's model: any nonzero value leaves the theorem.
OUTSIDE_MODEL = ("loss", "duplicate", "delay_s", "jitter_s")
# A MIATI below the design's widens the interval set the certificate is for.
MIATI_KEYS = {"tau_miati_s": "tau_miati_s", "tau_miati_f": "tau_miati_f"}
# The certified (tau_miati, tau_mati) box of each channel (design.json `timing`).
BOX_KEYS = ("tau_miati_s", "tau_mati_s", "tau_miati_f", "tau_mati_f")


@dataclass(frozen=True)
class Certificate:
    """The part of design.json that says whether and for what the design is certified."""

    design: str
    path: Path
    sha256: str
    eps: float
    method: str  # the method that issued the certificate ("none": nothing certifies)
    needs_miati: bool  # whether it also needs intervals of at least the MIATIs
    reason: str  # why it was issued, or why nothing certifies
    eps_star: float  # the repaired chain's eps* (NaN when it computed none)
    paper_eps_star: float  # the paper's chain's eps* (NaN when not finite)
    eps_certified: bool
    diss_certified: bool
    assumes_v2_zero: bool
    protocols: dict[str, str]  # channel ("slow", "fast") -> protocol kind
    timing: dict[str, float]  # BOX_KEYS -> seconds

    def box(self, channel: str) -> tuple[float, float]:
        """The certified (tau_miati, tau_mati) of a channel ("slow" or "fast"), seconds."""
        c = channel[0]
        return self.timing[f"tau_miati_{c}"], self.timing[f"tau_mati_{c}"]

    @property
    def certified(self) -> bool:
        return self.eps_certified and self.diss_certified

    def verdict(self, greek: bool = False) -> str:
        """One line: certified (by which method, at which epsilon, for which MATIs) or not."""
        e = "ε" if greek else "eps"
        if self.certified:
            return (
                f"certified by {self.method} at {e} = {self.eps:.3g} (tau_mati_s = "
                f"{self.timing['tau_mati_s']:.4g} s, tau_mati_f = "
                f"{self.timing['tau_mati_f'] * 1e3:.4g} ms)"
            )
        return f"NOT certified at {e} = {self.eps:.3g}: {self.reason}"


def read_certificate(path: Path) -> Certificate:
    """The certificate of one design.json (read through host_design.outputs.schema)."""
    try:
        doc = read_design_json(path)
    except DesignJsonError as e:
        raise HarnessToolError(str(e)) from None
    return Certificate(
        design=doc.name,
        path=path,
        sha256=doc.sha256,
        eps=doc.epsilon,
        method=doc.method,
        needs_miati=doc.needs_miati,
        reason=doc.reason,
        eps_star=math.nan if doc.eps_star is None else doc.eps_star,
        paper_eps_star=math.nan if doc.paper_eps_star is None else doc.paper_eps_star,
        eps_certified=doc.eps_certified,
        diss_certified=doc.diss_certified,
        assumes_v2_zero=doc.assumes_v2_zero,
        protocols=dict(doc.protocols),
        timing={k: doc.timing[k] for k in BOX_KEYS},
    )


def certificate_of_binary(exe: Path) -> Certificate:
    """The certificate of the design.json a harness binary was built from (`info`)."""
    proc = subprocess.run([str(exe), "info"], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise HarnessToolError(f"{exe.name} info failed: {proc.stderr.strip()}")
    try:
        info = json.loads(proc.stdout)
        path, sha = Path(info["design_json"]), str(info["design_sha256"])
    except (ValueError, KeyError, TypeError) as e:
        raise HarnessToolError(f"{exe.name} info: unexpected output: {e}") from e
    cert = read_certificate(path)
    if cert.sha256 != sha:
        raise HarnessToolError(
            f"{path} has changed since {exe.name} was built (SHA-256 differs); "
            "rebuild with `make designs` then `make -C harness all`"
        )
    return cert


def case_coverage(spec: dict[str, object], case: dict[str, object], cert: Certificate) -> str:
    """Why the theorem does not cover this case of a scenario; "" when it does."""
    if not cert.certified:
        return f"design {cert.design} {cert.verdict()}"
    net: dict[str, object] = {}
    for part in (spec.get("network"), case.get("network")):
        if isinstance(part, dict):
            net.update(part)
    for ch in ("slow", "fast"):
        used = net.get(f"{ch}_protocol", cert.protocols[ch])
        if used != cert.protocols[ch]:
            return f"{ch} protocol {used}, certified for {cert.protocols[ch]}"
    for key in OUTSIDE_MODEL:
        v = net.get(key, 0)
        if isinstance(v, int | float) and v != 0:
            return f"network {key} = {v} is outside the paper's model"
    if net.get("beyond_certificate") is True:
        return "beyond_certificate = true: intervals may exceed the certified MATIs"
    for key in ("tau_mati_s", "tau_mati_f"):
        v = net.get(key)
        if isinstance(v, int | float) and v > cert.timing[key] + 1e-12:
            return (
                f"{key} = {v} above the MATI certified by {cert.method} ({cert.timing[key]:.6g} s)"
            )
    # the direct certificate holds for every interval in (0, tau_mati] (docs/theory.md A12):
    # only the chain's needs the MIATI (its clock rate rho is set by tau_miati_s)
    for key, design_key in MIATI_KEYS.items() if cert.needs_miati else ():
        v = net.get(key)
        if isinstance(v, int | float) and v < cert.timing[design_key] - 1e-9:
            return f"{key} = {v} below the design's {cert.timing[design_key]}"
    if cert.assumes_v2_zero:
        v2 = case.get("v2", (spec.get("defaults") or {}).get("v2"))  # type: ignore[union-attr]
        if v2 not in (None, {"kind": "none"}):
            return "the design's bound assumes v2 = 0"
    return ""


@dataclass(frozen=True)
class DissCheck:
    """|xi|_E against the right-hand side of eqn: DISS at every recorded instant."""

    ratio_max: float | None  # None: a bound was not finite (e.g. no record at t = 0)
    t_at_max: float | None
    held: bool


def check_diss(run: Run) -> DissCheck:
    xi, bound = run.xi, run.columns["diss_bound"]
    if len(xi) == 0:
        raise HarnessToolError(f"{run.folder}/trace.csv has no rows")
    if not np.all(np.isfinite(bound)) or np.any(bound < 0):
        return DissCheck(None, None, False)
    # 0 / 0 (a zero error with a zero bound) is no violation.
    ratio = np.divide(xi, bound, out=np.where(xi > 0, np.inf, 0.0), where=bound > 0)
    i = int(np.argmax(ratio))
    if not math.isfinite(float(ratio[i])):
        return DissCheck(None, float(run.t[i]), False)
    return DissCheck(float(ratio[i]), float(run.t[i]), bool(np.all(xi <= bound)))
