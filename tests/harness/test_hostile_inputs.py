"""Hostile inputs at every harness boundary: scenario files, design.json and
LCM logs. Each gives one line naming what is wrong and exit status 2 from
the binaries (and a HarnessToolError from the Python tools), never a crash,
a traceback or a silently wrong run."""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys

import pytest
from conftest import DESIGNS, ROOT, SCENARIOS, one_line_error
from spo_harness.design import load_design
from spo_harness.lcmlog import read_log
from spo_harness.paths import HarnessToolError
from spo_harness.trace import load_run

PROFILES = (SCENARIOS / "profiles.toml").read_text()
INITIAL = "[initial]\nx_p = [0.1, 0.1]\nz_p = [-0.2, -0.2]\n"
TIMING = 'timing = "uniform"\n'
CASE0 = 'slug = "step_uniform"\n'
UNIFORM_V1 = 'v1 = { kind = "uniform", bound = 0.01 }'
RAMP_U = 'u = { kind = "ramp", a = 0.3, b = -0.2 }'

# name: (text replaced in profiles.toml, replacement, what the error line must say)
SCENARIO_ERRORS = {
    # wrong types
    "duration string": ("duration_s = 6.0", 'duration_s = "6"', "'duration_s' must be a number"),
    "seed fraction": ("seed = 11", "seed = 1.5", "'seed' must be an integer"),
    "seed beyond 2^53": ("seed = 11", "seed = 1e30", "'seed' must be an integer"),
    "negative seed": ("seed = 11", "seed = -1", "'seed' must be an integer"),
    "state not a list": ("x_p = [0.1, 0.1]", "x_p = 0.1", "'initial.x_p' must be a list"),
    "string in state": ("x_p = [0.1, 0.1]", 'x_p = [0.1, "a"]', "'initial.x_p' must be a list"),
    "initial not a table": (INITIAL, "initial = 3\n", "'initial' must be a table"),
    "timing not a string": (TIMING, "timing = 3\n", "'network.timing' must be a string"),
    "initial_sync string": (TIMING, TIMING + 'initial_sync = "yes"\n', "must be true or false"),
    "name integer": ('name = "profiles"', "name = 5", "'name' must be a string"),
    "u scalar": (RAMP_U, "u = 0.3", "'cases[2].u' must be a table or a list of tables"),
    "u empty list": (RAMP_U, "u = []", "'cases[2].u' is an empty list"),
    "cases a table": (
        PROFILES[PROFILES.index("[[cases]]") :],
        '[cases]\nname = "a"\n',
        "needs at least one [[cases]]",
    ),
    "case duration string": (CASE0, CASE0 + 'duration_s = "x"\n', "'cases[0].duration_s' must"),
    # unknown keys and kinds, missing keys
    "unknown network key": (TIMING, TIMING + "speed = 2\n", "unknown key 'network.speed'"),
    "unknown case key": (CASE0, CASE0 + 'colour = "red"\n', "unknown key 'cases[0].colour'"),
    "unknown signal key": ("bound = 0.01 }", "bound = 0.01, mean = 0.0 }", "'cases[0].v1.mean'"),
    "missing kind": (UNIFORM_V1, "v1 = { bound = 0.01 }", "missing 'cases[0].v1.kind'"),
    "missing design": ('design = "paper"\n', "", "missing 'design'"),
    "unknown protocol": (TIMING, TIMING + 'slow_protocol = "token"\n', "'token', expected"),
    "baseline not a case": ("seed = 11", 'seed = 11\nbaseline = "nope"', "'baseline' is 'nope'"),
    # durations and times
    "negative duration": ("duration_s = 6.0", "duration_s = -6.0", "'duration_s' must be in"),
    "negative case duration": (CASE0, CASE0 + "duration_s = -1.0\n", "'cases[0].duration_s'"),
    "record period 0": ("record_dt_s = 0.01", "record_dt_s = 0.0", "'record_dt_s' must be in"),
    "negative t_step": ("t_step = 1.0", "t_step = -1.0", "'cases[0].u.t_step' must be >= 0"),
    "delay beyond any run": ("delay_s = 0.0005", "delay_s = 1e300", "beyond the 1e+09 s a run may"),
    "zero duplicate gap": (TIMING, TIMING + "duplicate_gap_s = 0.0\n", "'duplicate_gap_s' > 0"),
    # non-finite numbers (TOML has nan and inf)
    "nan duration": ("duration_s = 6.0", "duration_s = nan", "'duration_s' must be a finite"),
    "nan in state": ("x_p = [0.1, 0.1]", "x_p = [0.1, nan]", "'initial.x_p' must hold finite"),
    "infinite delay": ("delay_s = 0.0005", "delay_s = inf", "delay_s' must be a finite"),
    "nan loss": (TIMING, TIMING + "loss = nan\n", "'network.loss' must be a finite"),
    "nan amplitude": ("amplitude = 0.8", "amplitude = nan", "'cases[1].u.amplitude'"),
    "infinite omega": ("omega = 3.0", "omega = inf", "'cases[1].u.omega' must be a finite"),
    # probabilities and noise parameters out of range
    "loss 1": (TIMING, TIMING + "loss = 1.0\n", "'network.loss' must be in [0, 1)"),
    "duplicate 2": (TIMING, TIMING + "duplicate = 2.0\n", "'network.duplicate' must be in [0, 1)"),
    "duplicate 1": (TIMING, TIMING + "duplicate = 1.0\n", "'network.duplicate' must be in [0, 1)"),
    "negative bound": ("bound = 0.01", "bound = -0.01", "'cases[0].v1.bound' must be >= 0"),
    "infinite bound": ("bound = 0.01", "bound = inf", "'cases[0].v1.bound' must be a finite"),
    "negative sigma": ("sigma = 0.01, clip = 0.02", "sigma = -0.01", "'cases[1].v1.sigma'"),
    "negative clip": ("clip = 0.02", "clip = -0.02", "'cases[1].v1.sigma' and 'clip'"),
    "zero rate": ("rate = 1.5", "rate = 0.0", "'cases[0].u.rate' must be > 0"),
    # timing: eqn: Stefan timer - Observer and the design's certificate
    "MATI below MIATI": (
        TIMING,
        TIMING + "tau_mati_s = 0.05\ntau_miati_s = 0.1\n",
        "case 'step_uniform': network: tau_miati_s = 0.100000 s exceeds tau_mati_s",
    ),
    "fast MIATI above MATI/2": (
        "tau_miati_f = 0.0035",
        "tau_miati_f = 0.005",
        "tau_miati_f = 0.005000 s exceeds tau_mati_f / 2",
    ),
    "negative MATI": ("tau_mati_f = 0.007", "tau_mati_f = -0.007", "tau_mati_f must be > 0"),
    "MATI above the design's": ("tau_mati_f = 0.007", "tau_mati_f = 0.5", "exceeds the design's"),
    "period outside [MIATI, MATI]": (
        "slow_period_s = 0.1",
        "slow_period_s = 0.2",
        "case 'ramp_delay': network: slow_period_s must lie in",
    ),
    "period without periodic timing": (
        TIMING,
        TIMING + "slow_period_s = 0.1\n",
        'apply only to timing = "periodic"',
    ),
    # protocols (the names of ProtocolKind in harness/src/design.hpp)
    "misspelt fast protocol": (
        TIMING,
        TIMING + 'fast_protocol = "round robin"\n',
        "'network.fast_protocol' is 'round robin', expected single, round_robin or tod",
    ),
    "protocol not a string": (TIMING, TIMING + "fast_protocol = 2\n", "'network.fast_protocol'"),
    "recover not a bool": (
        "seed = 11",
        'seed = 11\nrecover_on_divergence = "yes"',
        "'recover_on_divergence' must be true or false",
    ),
    # cases
    "bad slug": (CASE0, 'slug = "Bad Slug"\n', "'cases[0].slug' must be non-empty"),
    "duplicate slug": ('slug = "sine_gauss"', 'slug = "step_uniform"', "two cases have the slug"),
    "too many noise rows": (
        UNIFORM_V1,
        'v1 = [{ kind = "none" }, { kind = "none" }, { kind = "none" }]',
        "case 'step_uniform': v1 has 3 entries, the design has 1",
    ),
}


@pytest.mark.parametrize("name", sorted(SCENARIO_ERRORS))
def test_bad_scenario_gives_one_line_naming_the_problem(harness, tmp_path, name):
    old, new, expect = SCENARIO_ERRORS[name]
    assert old in PROFILES, name
    path = tmp_path / "bad.toml"
    path.write_text(PROFILES.replace(old, new, 1))
    out = tmp_path / "out"
    line = one_line_error(harness.cmd("run", "--scenario", str(path), "--out", str(out)))
    assert line.startswith("spo-harness: error: scenario "), line
    assert str(path) in line and expect in line, line
    # Every case is checked before the first runs: nothing is left behind.
    assert not out.exists()
    # The live roles check the same way, before opening the bus.
    slug = expect.split("case '")[1].split("'")[0] if "case '" in expect else "step_uniform"
    live = harness.cmd("live", "--role", "observer", "--scenario", str(path),
                       "--case", slug, "--url", "memq://")  # fmt: skip
    assert expect in one_line_error(live)


def test_the_shipped_scenarios_pass_the_same_checks(harness):
    for scenario, design in [
        ("paper_inputs", "paper"), ("paper_noise", "paper"), ("profiles", "paper"),
        ("live", "paper"), ("multinode", "multinode"), ("soak", "paper"),
        ("soak_multinode", "multinode"),
    ]:  # fmt: skip
        proc = harness.cmd(
            "run", "--scenario", str(SCENARIOS / f"{scenario}.toml"),
            "--duration", "0.01", "--out", "/dev/null/never", design=design,
        )  # fmt: skip
        # Validation passed; the run then fails only on the impossible out dir.
        assert "cannot create /dev/null/never" in one_line_error(proc), scenario


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["--duration", "-1"], "--duration must be in (0, 1000000000]"),
        (["--duration", "nan"], "--duration must be a number"),
        (["--seed", "1e30"], "--seed must be an integer"),
        (["--seed", "x"], "--seed must be a number"),
        (["--drain", "sometimes"], "--drain must be arrival or record"),
        (["--tolerance", "1"], "run takes no option --tolerance"),
        (["stray.toml"], "run: unexpected argument 'stray.toml'"),
        (["--case", "nope"], "no case 'nope'"),
    ],
)
def test_bad_run_arguments(harness, tmp_path, args, expect):
    proc = harness.cmd("run", "--scenario", str(SCENARIOS / "profiles.toml"),
                       "--out", str(tmp_path / "o"), *args)  # fmt: skip
    assert expect in one_line_error(proc)


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["--peer-timeout", "-1"], "--peer-timeout must be >= 0"),
        (["--speed", "0"], "--speed must be > 0"),
        (["--case", "nope"], "no case 'nope'"),
        (["--role", "referee"], "--role must be plant, observer or monitor"),
        (["--url", "udpm://239.255.76.67:7667"], "must carry ?ttl=0"),
        (["--url", "udpm://239.255.76.67:7667?ttl=1"], "must carry ?ttl=0"),
        (["--url", "udpm://239.255.76.67:7667?ttl=01"], "must carry ?ttl=0"),
    ],
)
def test_bad_live_arguments(harness, args, expect):
    base = {"--role": "observer", "--scenario": str(SCENARIOS / "live.toml"), "--case": "u_ramp",
            "--url": "memq://"}  # fmt: skip
    for k, v in zip(args[::2], args[1::2], strict=True):
        base[k] = v
    flat = [x for kv in base.items() for x in kv]
    assert expect in one_line_error(harness.cmd("live", *flat))


# ------------------------------------------------------------------ design.json

GOOD_DESIGN = json.loads((DESIGNS / "paper" / "design.json").read_text())


def _set(path, value):
    def f(d):
        for k in path[:-1]:
            d = d[k]
        if value is KeyError:
            del d[path[-1]]
        else:
            d[path[-1]] = value

    return f


# name: (mutation, what the one Python reader of design.json, host_design.outputs.schema through
# spo_harness.design.load_design, says). The binary parses no design.json (its design is
# compiled in, harness/spo_model.h): it refuses any file but the one it was built from.
DESIGN_ERRORS = {
    "no plant": (_set(["plant"], KeyError), "missing key plant"),
    "no A11": (_set(["plant", "A11"], KeyError), "missing key plant.A11"),
    "no L2f": (_set(["gains", "L2f"], KeyError), "missing key gains.L2f"),
    "no nodes": (_set(["nodes"], KeyError), "missing key nodes"),
    "no MATI": (_set(["timing", "tau_mati_s"], KeyError), "missing key timing.tau_mati_s"),
    "no diss.k": (_set(["diss", "k"], KeyError), "missing key diss.k"),
    "no fixed": (_set(["fixed"], KeyError), "missing key fixed"),
    "A12 shape": (_set(["plant", "A12"], [[1.0]]), "plant.A12 is 1x1, expected 2x2"),
    "ragged A11": (_set(["plant", "A11"], [[1.0, 2.0], [3.0]]), "plant.A11 must be"),
    "string in A11": (_set(["plant", "A11"], [[1.0, "x"], [3.0, 4.0]]), "plant.A11 must be"),
    "A11 scalar": (_set(["plant", "A11"], 3.0), "plant.A11 must be"),
    "nodes an object": (_set(["nodes"], {"a": 1}), "nodes must be a non-empty list"),
    "node a string": (_set(["nodes", 0], "slow"), "nodes[0] must be an object"),
    "fractional row": (_set(["nodes", 0, "first"], 0.5), "nodes[0].first must be an integer"),
    "huge count": (_set(["nodes", 0, "count"], 1e300), "nodes[0].count must be an integer"),
    "unknown channel": (_set(["nodes", 0, "channel"], "medium"), "'medium', expected slow"),
    "negative epsilon": (_set(["plant", "epsilon"], -1), "plant.epsilon must be a number > 0"),
    "unknown protocol": (
        _set(["protocol", "slow", "kind"], "token"),
        "protocol.slow.kind is 'token', expected single, round_robin or tod",
    ),
    "negative gain": (_set(["diss", "gamma_v1"], -1.0), "diss.gamma_v1 must be >= 0"),
    "q_sig 99": (_set(["fixed", "q_sig"], 99), "fixed.q_sig must be an integer in [0, 31]"),
    "MIATI above MATI": (_set(["timing", "tau_miati_s"], 1.0), "0 < tau_miati <= tau_mati"),
    "unknown key": (_set(["mati", "T_star2"], 1.0), "unknown key mati.T_star2"),
    "top level a list": (lambda d: d.clear(), "missing key name"),
}
NOT_BUILT_FROM = "is not the design.json this binary's configuration was generated from"


@pytest.mark.parametrize("name", sorted(DESIGN_ERRORS))
def test_bad_design_json_gives_one_line_naming_the_key(harness, tmp_path, name):
    mutate, expect = DESIGN_ERRORS[name]
    d = copy.deepcopy(GOOD_DESIGN)
    mutate(d)
    path = tmp_path / "design.json"
    path.write_text(json.dumps(d))
    proc = harness.cmd("run", "--scenario", str(SCENARIOS / "profiles.toml"),
                       "--design", str(path), "--out", str(tmp_path / "o"))  # fmt: skip
    line = one_line_error(proc)
    assert line.startswith(f"spo-harness: error: {path} ") and NOT_BUILT_FROM in line, line
    with pytest.raises(HarnessToolError, match="design.json .*" + re.escape(expect)):
        load_design(path)


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("", "not valid JSON"),
        ("{ nope", "not valid JSON"),
        ("[1, 2]", "the top level must be an object"),
        (
            json.dumps(GOOD_DESIGN).replace('"epsilon": 0.016', '"epsilon": 1e400'),
            "plant.epsilon must be a finite number",
        ),
    ],
)
def test_unparsable_design_json(harness, tmp_path, text, expect):
    path = tmp_path / "design.json"
    path.write_text(text)
    proc = harness.cmd("replay", str(tmp_path / "x.lcmlog"), "--design", str(path))
    assert NOT_BUILT_FROM in one_line_error(proc)
    with pytest.raises(HarnessToolError, match=r"design\.json .*" + re.escape(expect)):
        load_design(path)


def test_design_path_that_is_a_directory_or_missing(harness, tmp_path):
    for path, expect in [(tmp_path, "is a directory"), (tmp_path / "none.json", "cannot read")]:
        proc = harness.cmd("run", "--scenario", str(SCENARIOS / "profiles.toml"),
                           "--design", str(path))  # fmt: skip
        assert expect in one_line_error(proc)


# --------------------------------------------------------------------- LCM logs


def _corruptions(log: bytes):
    # An event: marker (4 bytes), event number, timestamp (8 each), channel
    # length, payload length (4 each), channel, payload.
    return {
        "truncated payload": (log[:-7], "truncated (channel and payload need"),
        "truncated header": (log[:20], "event 0 at byte 0: truncated (20 bytes left"),
        "bad marker": (b"\x00" + log[1:], "event 0 at byte 0: no LCM event marker"),
        "garbage between events": (None, "no LCM event marker"),
        "negative payload length": (log[:24] + b"\xff\xff\xff\xff" + log[28:], "corrupt log"),
        "empty": (b"", "holds no LCM event"),
    }


@pytest.fixture(scope="module")
def small_log(tmp_path_factory, harness):
    out = tmp_path_factory.mktemp("small_log")
    profiles = str(SCENARIOS / "profiles.toml")
    proc = harness.cmd("run", "--scenario", profiles, "--case", "step_uniform",
                       "--duration", "0.5", "--out", str(out))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return (out / "step_uniform" / "run.lcmlog").read_bytes()


@pytest.mark.parametrize(
    "name",
    ["truncated payload", "truncated header", "bad marker", "garbage between events",
     "negative payload length", "empty"],
)  # fmt: skip
def test_corrupt_log_files_are_refused_by_check_log_replay_and_python(
    harness, tmp_path, small_log, name
):
    data, expect = _corruptions(small_log)[name]
    if name == "garbage between events":
        # After the first complete event: lcm.EventLog would skip to the next marker.
        lengths = int.from_bytes(small_log[20:24], "big"), int.from_bytes(small_log[24:28], "big")
        first = 28 + sum(lengths)
        data = small_log[:first] + b"garbage!" + small_log[first:]
        expect = f"event 1 at byte {first}: no LCM event marker"
    path = tmp_path / "bad.lcmlog"
    path.write_bytes(data)
    for cmd in (["check-log", str(path)], ["replay", str(path)]):
        line = one_line_error(harness.cmd(*cmd))
        assert str(path) in line, line
        if expect:
            assert expect in line, line
    with pytest.raises(HarnessToolError, match=re.escape(expect.split(" (")[0])):
        read_log(path)


def test_missing_log_files(harness, tmp_path):
    for cmd in ("check-log", "replay"):
        assert "no such log file" in one_line_error(harness.cmd(cmd, str(tmp_path / "x")))
        assert "no such log file" in one_line_error(harness.cmd(cmd, str(tmp_path)))
    with pytest.raises(HarnessToolError, match="does not exist"):
        read_log(tmp_path / "x")


# ----------------------------------------------------------------- Python tools


def python_tool(module, *args):
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True,
                          check=False, cwd=ROOT / "harness")  # fmt: skip


@pytest.mark.slow
def test_demo_refuses_a_scenario_without_a_design(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(PROFILES.replace('design = "paper"\n', ""))
    line = one_line_error(python_tool("spo_harness.demo", "--out", str(tmp_path), str(path)))
    assert "'design' must name the design" in line
    path.write_text(PROFILES.replace("seed = 11", "seed = -1"))
    line = one_line_error(python_tool("spo_harness.demo", "--out", str(tmp_path), str(path)))
    assert "'seed' must be an integer" in line


def test_live_tool_refuses_bad_arguments(harness, tmp_path):
    exe = str(harness.exe("paper"))
    line = one_line_error(python_tool("spo_harness.live", "--bin", exe, "--scenario",
                                      str(SCENARIOS / "live.toml"), "--case", "u_ramp",
                                      "--speed", "0"))  # fmt: skip
    assert "--speed must be > 0" in line
    line = one_line_error(python_tool("spo_harness.live", "--bin", exe, "--scenario",
                                      str(tmp_path / "none.toml"), "--case", "u_ramp"))  # fmt: skip
    assert "none.toml" in line
    line = one_line_error(python_tool("spo_harness.live", "--bin", exe, "--scenario",
                                      str(SCENARIOS / "live.toml"), "--case", "u_ramp",
                                      "--url", "udpm://239.255.76.67:7667"))  # fmt: skip
    assert "ttl=0" in line
    # A case the scenario does not have: every role refuses it before opening the bus,
    # and the tool does not claim results it did not write.
    proc = python_tool("spo_harness.live", "--bin", exe, "--scenario", str(SCENARIOS / "live.toml"),
                       "--case", "nope", "--out", str(tmp_path / "out"))  # fmt: skip
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "live monitor: spo-harness: error: " in proc.stdout and "nope" in proc.stdout
    assert "run.lcmlog and trace.csv in" not in proc.stdout
    assert not (tmp_path / "out").exists()


def test_truncated_or_foreign_run_folders(harness, tmp_path):
    src = harness.run("profiles", "step_uniform").folder
    text = (src / "trace.csv").read_text()
    lines = text.splitlines()
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "run.json").write_text((src / "run.json").read_text())
    # A trace cut inside its 8th line (a monitor killed mid-write).
    (folder / "trace.csv").write_text("\n".join(lines[:7]) + "\n" + lines[7][:40])
    with pytest.raises(HarnessToolError, match=r"trace\.csv: line 8 has \d+ values, the header"):
        load_run(folder)
    (folder / "trace.csv").write_text(lines[0] + "\n" + lines[1].replace(",", ",x", 1) + "\n")
    with pytest.raises(HarnessToolError, match=r"line 2: could not convert"):
        load_run(folder)
    # Header only: a run whose records were all skipped reads as zero rows.
    (folder / "trace.csv").write_text(lines[0] + "\n")
    assert len(load_run(folder).t) == 0
    (folder / "trace.csv").write_text(text)
    assert len(load_run(folder).t) == len(lines) - 1
    (folder / "run.json").write_text('{"scenario": ')
    with pytest.raises(HarnessToolError, match=r"run\.json is not readable JSON"):
        load_run(folder)


def test_bad_replay_and_check_log_arguments(harness, tmp_path, small_log):
    path = tmp_path / "ok.lcmlog"
    path.write_bytes(small_log)
    assert harness.cmd("replay", str(path)).returncode == 0
    for args, expect in [
        (["replay", str(path), "--tolerance", "-1"], "--tolerance must be >= 0"),
        (["replay", str(path), "--tolerance", "inf"], "--tolerance must be a number"),
        (["replay"], "replay needs one FILE"),
        (["check-log", str(path), str(path)], "check-log: unexpected argument"),
        (["check-log", str(path), "--design", "x"], "check-log takes no option --design"),
    ]:
        assert expect in one_line_error(harness.cmd(*args)), args
