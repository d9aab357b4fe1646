"""`make demo`'s driver: figures, summary.json and summary.md from real runs."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from conftest import DESIGNS, ROOT, SCENARIOS
from PIL import Image
from spo_harness.trace import load_run

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """One demo run (the two paper scenarios and, by default, the DISS figure)."""
    out = tmp_path_factory.mktemp("demo")
    scenarios = [str(SCENARIOS / "paper_inputs.toml"), str(SCENARIOS / "paper_noise.toml")]
    proc = subprocess.run(
        [sys.executable, "-m", "spo_harness.demo", "--out", str(out), *scenarios],
        capture_output=True, text=True, check=False, cwd=ROOT / "harness",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return out, proc.stdout, json.loads((out / "summary.json").read_text())


def design_json(name):
    return json.loads((DESIGNS / name / "design.json").read_text())


@pytest.mark.slow
def test_demo_writes_figures_and_summary(demo):
    tmp_path, stdout, rows = demo
    assert f"demo: summary {tmp_path / 'summary.json'}" in stdout
    for name in ("paper_inputs.png", "paper_noise.png"):
        img = Image.open(tmp_path / name)
        assert img.size[0] > 600 and img.size[1] > 400
    paper = [r for r in rows if r["scenario"].startswith("paper_")]
    assert [r["case"] for r in paper[:4]] == [
        "u_s = t",
        "u_s = 0.5 t + 100",
        "u_s = 100",
        "u_s = 0",
    ]
    assert len(paper) == 7
    for r in rows:
        run = load_run(tmp_path / r["scenario"] / r["run_folder"].rsplit("/", 1)[-1])
        # The ultimate bound is the largest |xi|_E over the last fifth of the run
        # (its first instant included: 1e-9 s absorbs the rounding of 0.8 t_end).
        t, xi = run.t, run.xi
        assert t[0] == 0.0
        assert r["ultimate_bound"] == float(xi[t >= 0.8 * t[-1] - 1e-9].max())
        assert r["packets_sent"] == run.meta["sent"] and r["packets_sent"]["slow"] > 0
    noise = {r["case"]: r for r in rows if r["scenario"] == "paper_noise"}
    assert (
        noise["v1 = 0.04 sin(25 t)"]["ultimate_bound_vs_baseline"]
        > 2 * noise["v1 = 0.02 sin(50 t)"]["ultimate_bound_vs_baseline"]
    )
    md = (tmp_path / "summary.md").read_text()
    assert "| paper_inputs | paper | u_s = t |" in md and "paper_noise.png" in md
    assert np.isfinite([r["ultimate_bound"] for r in rows]).all()


def test_demo_says_which_design_is_certified(demo):
    """Both designs are certified, by the method design.json's `certificate` names, with
    the repaired chain's eps* beside it and the design tool's conservatism figure."""
    tmp_path, stdout, rows = demo
    md = (tmp_path / "summary.md").read_text()
    seen = set()
    for r in rows:
        d = design_json(r["design"])
        certified = d["eps_certified"] and d["diss"]["certified"]
        assert r["design_certified"] is certified
        assert r["certificate_method"] == d["certificate"]["method"]
        chain = d["certificates"]["singular_perturbation"]["eps_star"]
        assert r["eps"] == d["plant"]["epsilon"] and r["eps_star"] == chain
        seen.add((r["design"], certified, d["certificate"]["method"]))
    # the paper design is certified by the direct method at its own eps (theory.md A16)
    assert seen == {("paper", True, "direct"), ("multinode", True, "direct")}
    for name in ("paper", "multinode"):
        d = design_json(name)
        tm, ct = d["timing"], d["certificate"]
        assert (tm["tau_mati_s"], tm["tau_mati_f"]) == (ct["tau_mati_s"], ct["tau_mati_f"])
        chain = d["certificates"]["singular_perturbation"]["eps_star"]
        assert (
            f"| {name} | {d['plant']['epsilon']:.3g} | direct | {tm['tau_mati_s']:.4g} | "
            f"{tm['tau_mati_f']:.4g} | {chain:.3g} | {d['mati']['eps_star']:.3g} | **certified**"
        ) in md
        assert (
            f"demo: design  {name} certified by direct at eps = {d['plant']['epsilon']:.3g} "
            f"(tau_mati_s = {tm['tau_mati_s']:.4g} s, tau_mati_f = "
            f"{tm['tau_mati_f'] * 1e3:.4g} ms)"
        ) in stdout
        assert f"demo: chain   {name} repaired singular-perturbation chain eps* = {chain:.3g}" in (
            stdout
        )
        fig = DESIGNS / name / "conservatism.png"
        assert fig.read_bytes()[:8] == PNG_SIGNATURE and d["conservatism"]["figure"] == fig.name
        assert f"{fig.name} (certified boxes against periodic sampling)" in stdout
    assert ct["method"] == "direct"
    # the paper's runs inside the certified box (worst-case timing at 0.15 s and 7 ms <=
    # 7.24 ms, no loss) are now checked against eqn: DISS, and the bound holds
    paper = [r for r in rows if r["scenario"].startswith("paper_")]
    assert paper and all(r["diss_covered"] for r in paper)
    assert all(r["diss_bound_held"] and r["diss_ratio_max"] <= 1.0 for r in paper)
    assert "paper_inputs | u_s = t |" in md


def covered_cases(spec, design):
    """Cases of a scenario inside the model design.json certifies (docs/design.md,
    "For simulators"): its protocols, no loss, duplication or delay."""
    proto = {ch: design["protocol"][ch]["kind"] for ch in ("slow", "fast")}
    out = []
    for c in spec["cases"]:
        net = {**spec.get("network", {}), **c.get("network", {})}
        if all(net.get(f"{ch}_protocol", proto[ch]) == proto[ch] for ch in proto) and not any(
            net.get(k, 0) for k in ("loss", "duplicate", "delay_s", "jitter_s")
        ):
            out.append(c)
    return out


def signal_sup(sig, rows):
    """Largest Euclidean norm a noise signal (one table or one per row) can reach."""
    tables = sig if isinstance(sig, list) else [sig] * rows
    per_row = []
    for s in tables:
        kind = s["kind"]
        if kind == "none":
            per_row.append(0.0)
        elif kind == "uniform":
            per_row.append(s["bound"])
        elif kind == "sinusoid":
            per_row.append(abs(s["amplitude"]))
        elif kind == "gaussian":
            per_row.append(s.get("clip", 3 * s["sigma"]))
        else:
            raise AssertionError(f"noise kind {kind}: extend signal_sup")
    return float(np.linalg.norm(per_row))


def test_demo_diss_figure_and_bound_on_the_certified_design(demo):
    tmp_path, stdout, rows = demo
    path = tmp_path / "multinode_diss.png"
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    with Image.open(path) as img:
        img.verify()
    with Image.open(path) as img:
        assert img.format == "PNG" and img.size[0] > 600 and img.size[1] > 600
    assert (
        f"demo: figure  {path}" in stdout
        and "- multinode_diss.png" in (tmp_path / "summary.md").read_text()
    )

    spec = tomllib.loads((SCENARIOS / "multinode.toml").read_text())
    d = design_json(spec["design"])
    assert d["eps_certified"] is True
    expected = covered_cases(spec, d)
    got = [r for r in rows if r["scenario"] == spec["name"]]
    # Exactly the covered cases are run, every one of them flagged as covered.
    assert [r["case"] for r in got] == [c["name"] for c in expected]
    assert all(r["diss_covered"] is True for r in got)
    # Among them, one with a ramp input and bounded noise on both channels.
    defaults = spec.get("defaults", {})
    ramp_noise = [
        c for c in expected
        if {**defaults, **c}["u"]["kind"] == "ramp"
        and signal_sup({**defaults, **c}["v1"], 3) > 0
        and signal_sup({**defaults, **c}["v2"], 2) > 0
    ]  # fmt: skip
    assert ramp_noise

    md = (tmp_path / "summary.md").read_text()
    diss = d["diss"]
    for r, case in zip(got, expected, strict=True):
        run = load_run(tmp_path / spec["name"] / case["slug"])
        t, xi, bound = run.t, run.xi, run.columns["diss_bound"]
        ratio = xi / bound
        assert r["diss_ratio_max"] == pytest.approx(float(ratio.max()), rel=1e-12)
        assert r["diss_ratio_max_t_s"] == float(t[np.argmax(ratio)])
        # The theorem's guarantee at every recorded instant.
        assert ratio.max() <= 1.0 and r["diss_bound_held"] is True
        assert f"| {spec['name']} | {r['case']} | {r['diss_ratio_max']:.4g} |" in md

        # The recorded bound is eqn: DISS with design.json's constants: between
        # the sups seen at the records (the harness also evaluates noise at the
        # transmissions) and the sups the noise models allow.
        u, v1_model, v2_model = ({**defaults, **case}[k] for k in ("u", "v1", "v2"))
        udot = {"constant": 0.0, "ramp": abs(u.get("a", 0.0))}[u["kind"]]
        transient = diss["k"] * xi[0] * np.exp(-diss["rate"] * t) + diss["gamma_udot"] * udot
        v1, v2 = run.block("v1"), run.block("v2")
        v1_seen = np.maximum.accumulate(np.linalg.norm(v1, axis=1))
        v2_seen = np.maximum.accumulate(np.linalg.norm(v2, axis=1))
        lower = transient + diss["gamma_v1"] * v1_seen + diss["gamma_v2"] * v2_seen
        upper = transient + (
            diss["gamma_v1"] * signal_sup(v1_model, v1.shape[1])
            + diss["gamma_v2"] * signal_sup(v2_model, v2.shape[1])
        )
        assert np.all(bound >= lower * (1 - 1e-6)) and np.all(bound <= upper * (1 + 1e-6))
        if np.all(upper == transient):  # noise-free: the bound is known exactly
            np.testing.assert_allclose(bound, transient, rtol=1e-6)
            # and at t = 0 with u constant, |xi(0)| / (k |xi(0)|) = 1 / k.
            if udot == 0.0:
                assert r["diss_ratio_max"] == pytest.approx(1 / diss["k"], rel=1e-6)
