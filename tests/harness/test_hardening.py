"""The harness holes of issue 10 ("inputs that lie"), one test each: a
scenario name that escapes the results folder, symlinks inside --out, the
true cause of unwritten records, the probability ranges, a log without its
run header, and a packet rate that would flood the run."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys

import lcm
import numpy as np
import pytest
from conftest import ROOT, SCENARIOS, one_line_error
from spo_harness.lcmlog import read_log

PROFILES = (SCENARIOS / "profiles.toml").read_text()


def scenario(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------------- results stay under --out


def test_a_scenario_name_that_leaves_the_results_folder_is_refused(harness, tmp_path):
    deep = tmp_path / "a" / "b" / "c" / "d"
    deep.mkdir(parents=True)
    path = scenario(tmp_path, PROFILES.replace('name = "profiles"', 'name = "../../../../escaped"'))
    # Without --out the results would go to build/runs/<name>, relative to the cwd.
    line = one_line_error(harness.cmd("run", "--scenario", str(path), cwd=deep))
    assert "'name' is '../../../../escaped': it names the results folder" in line
    assert list(tmp_path.rglob("escaped*")) == [] and list(deep.iterdir()) == []
    for bad in ("", ".", "Upper", "a/b", "x" * 65):
        path = scenario(tmp_path, PROFILES.replace('name = "profiles"', f'name = "{bad}"'))
        assert "it names the results folder" in one_line_error(
            harness.cmd("run", "--scenario", str(path), "--out", str(tmp_path / "o"))
        )


def test_an_empty_out_is_refused(harness, tmp_path):
    line = one_line_error(harness.cmd("run", "--scenario", str(SCENARIOS / "profiles.toml"),
                                      "--out", "", cwd=tmp_path))  # fmt: skip
    assert "--out must name a folder" in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("record", ["full", "decimated"])
def test_symlinks_inside_out_are_replaced_not_followed(harness, tmp_path, record):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    other = tmp_path / "other_dir"
    other.mkdir()
    (other / "keep.txt").write_text("keep\n")
    out = tmp_path / "out"
    # A run folder whose files are symlinks to a victim ...
    (out / "step_uniform").mkdir(parents=True)
    for name in ("trace.csv", "run.json", "run.lcmlog", "windows.csv"):
        (out / "step_uniform" / name).symlink_to(victim)
    # ... and a run folder that is itself a symlink to another folder.
    (out / "sine_gauss").symlink_to(other, target_is_directory=True)
    proc = harness.cmd("run", "--scenario", str(SCENARIOS / "profiles.toml"), "--out", str(out),
                       "--case", "step_uniform", "--case", "sine_gauss", "--duration", "0.5",
                       "--record", record)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert victim.read_text() == "precious\n"
    assert sorted(p.name for p in other.iterdir()) == ["keep.txt"]
    for slug in ("step_uniform", "sine_gauss"):
        folder = out / slug
        assert folder.is_dir() and not folder.is_symlink()
        files = sorted(p.name for p in folder.iterdir())
        assert files == (["run.json", "run.lcmlog", "trace.csv"] if record == "full"
                         else ["run.json", "windows.csv"])  # fmt: skip
        assert not any(p.is_symlink() for p in folder.iterdir())
        assert json.loads((folder / "run.json").read_text())["slug"] == slug
    # Nothing left behind but the two folders (no temporary directories).
    assert sorted(p.name for p in out.iterdir()) == ["sine_gauss", "step_uniform"]


# Where a write first fails depends on the size limit and on stdio's buffer
# (the file system's block size), so which role meets it first varies: every
# limit from the first kilobytes to past the whole output must end the run
# with one error line, whichever role's write failed.
@pytest.mark.parametrize("limit_kib", [4, 64, 131, 240, 355, 470])
def test_a_run_that_fails_while_writing_leaves_the_previous_results_as_they_were(
    harness, tmp_path, limit_kib
):
    out = tmp_path / "out"
    harness.run_case(SCENARIOS / "profiles.toml", "step_uniform", out, "--duration", "1")
    before = {p.name: p.read_bytes() for p in (out / "step_uniform").iterdir()}

    for limit in range(limit_kib * 1024, (limit_kib + 16) * 1024, 4093):
        # In the child: writes beyond the limit fail with EFBIG.
        def small_files(limit: int = limit) -> None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

        proc = subprocess.run(
            [str(harness.exe("paper")), "run", "--scenario", str(SCENARIOS / "profiles.toml"),
             "--case", "step_uniform", "--out", str(out), "--seed", "5"],
            capture_output=True, text=True, check=False, preexec_fn=small_files,
        )  # fmt: skip
        assert "cannot write" in one_line_error(proc), limit
        assert {p.name: p.read_bytes() for p in (out / "step_uniform").iterdir()} == before, limit
        # No temporary folder left.
        assert [p.name for p in out.iterdir()] == ["step_uniform"], limit


@pytest.mark.slow
def test_the_live_monitor_replaces_a_planted_symlink(harness, tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    dest = tmp_path / "live" / "u_ramp"
    dest.mkdir(parents=True)
    (dest / "trace.csv").symlink_to(victim)
    # A monitor alone (no plant on this memq:// bus) gives up after its
    # peer timeout and keeps what it has: exit 3, its folder written.
    proc = harness.cmd("live", "--role", "monitor", "--scenario", str(SCENARIOS / "live.toml"),
                       "--case", "u_ramp", "--url", "memq://", "--peer-timeout", "0.1",
                       "--out", str(dest))  # fmt: skip
    assert proc.returncode == 3, proc.stderr
    assert victim.read_text() == "precious\n"
    assert not (dest / "trace.csv").is_symlink()
    assert (dest / "trace.csv").read_text().startswith("t,xi_norm,diss_bound")
    assert json.loads((dest / "monitor.json").read_text())["completed"] is False


@pytest.mark.slow
def test_the_demo_writes_its_files_without_following_symlinks(tmp_path):
    short = scenario(tmp_path, (SCENARIOS / "paper_noise.toml").read_text()
                     .replace("duration_s = 40.0", "duration_s = 1.0"), "short.toml")  # fmt: skip
    out = tmp_path / "demo"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    for name in ("summary.json", "summary.md", "paper_noise.png"):
        (out / name).symlink_to(victim)
    proc = subprocess.run(
        [sys.executable, "-m", "spo_harness.demo", "--out", str(out), "--diss", "none", str(short)],
        capture_output=True, text=True, check=False, cwd=ROOT / "harness",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert victim.read_text() == "precious\n"
    for name in ("summary.json", "summary.md", "paper_noise.png"):
        assert (out / name).is_file() and not (out / name).is_symlink()
    assert (out / "paper_noise.png").read_bytes()[:4] == b"\x89PNG"


# ------------------------------------------------ the true cause of unwritten records


def test_absurd_plant_values_are_explained_as_non_finite_rejections(harness, tmp_path):
    # x_p = 1e300: every output packet is beyond float32, the firmware rejects
    # it as non-finite; not a queue overflow.
    path = scenario(tmp_path, PROFILES.replace("x_p = [0.1, 0.1]", "x_p = [1e300, 0.1]"))
    proc = harness.cmd("run", "--scenario", str(path), "--case", "step_uniform",
                       "--out", str(tmp_path / "o"))  # fmt: skip
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert (
        "601 records not written: 601 because the firmware rejected a non-finite packet value"
        in proc.stdout
    )
    assert "run failed: no record written" in proc.stdout and "queue" not in proc.stdout
    meta = json.loads((tmp_path / "o" / "step_uniform" / "run.json").read_text())
    assert meta["unwritten_records"]["nonfinite_rejection"] == 601 == meta["incomplete_records"]
    assert meta["unwritten_records"]["queue_overflow"] == 0
    last = read_log(tmp_path / "o" / "step_uniform" / "run.lcmlog")["SPO_ESTIMATE"][-1]
    assert last.rejected_nonfinite > 0 and last.queue_overflows == 0
    # A ramp of 1e300: the plant state itself overflows; said so.
    path = scenario(tmp_path, PROFILES.replace("a = 0.3, b = -0.2", "a = 1e300, b = 0.0"))
    (line,) = summary_lines(harness, path, "--case", "ramp_delay", rc=1)
    assert line["unwritten"]["nonfinite_rejection"] > 0 and line["unwritten"]["queue_overflow"] == 0
    assert line["status"].startswith("|xi|_E is not finite at t = ")


def summary_lines(harness, path, *args, rc=0, build="f32", design="paper"):
    proc = harness.cmd("run", "--scenario", str(path), "--summary", *args, build=build,
                       design=design)  # fmt: skip
    assert proc.returncode == rc, proc.stdout + proc.stderr
    return [json.loads(x) for x in proc.stdout.splitlines()]


@pytest.fixture(scope="module")
def unstable_design(harness) -> str:
    """A design whose observer, run beyond its certified slow MATI, diverges: the paper
    plant with a slow gain L1s = (1, 40) certified for tau_mati_s = 5 ms
    (built_designs.py, paper_unstable).

    At the scenario's 0.15 s slow interval (beyond_certificate) each slow jump
    multiplies the error by about 1 - 0.15 * 40 * 1.9 = -10, so the float estimate
    passes the design's ranges within a second (the firmware's divergence flag)
    and overflows to inf and NaN a few seconds later (the harness's own check)."""
    return harness.use("paper_unstable")


BEYOND_SLOW_MATI = "tau_mati_s = 0.15\ntau_miati_s = 0.1\nbeyond_certificate = true\n"


def test_a_diverged_estimate_is_detected_and_its_records_counted(
    harness, unstable_design, tmp_path
):
    # Slow packets every 0.15 s to an observer certified for 5 ms: its estimate
    # grows tenfold per slow packet, beyond range first, then not finite.
    fast = "tau_miati_f = 0.0035\n"
    text = PROFILES.replace(fast, fast + BEYOND_SLOW_MATI, 1)
    path = scenario(tmp_path, text)
    (line,) = summary_lines(harness, path, "--case", "step_uniform", rc=1, design=unstable_design)
    assert line["diverged"] is True and line["status"].startswith("diverged at t = ")
    t_div = line["diverged_at_s"]
    assert 0 < t_div < 6
    assert line["unwritten"]["divergence"] == line["records"] - line["records_written"] > 0
    # The firmware's flag (beyond range) comes first and is reported on its own keys;
    # only the harness's (not finite) fails the run and leaves records unwritten.
    assert line["fw_diverged"] is True and 0 < line["fw_diverged_at_s"] < t_div
    assert line["divergences"] == 1 and line["rejected_range"] == 0
    # The full record shows it: every estimate from then on carries the
    # sticky flag, the first has a non-finite state, and no trace row is written after it.
    proc = harness.cmd("run", "--scenario", str(path), "--case", "step_uniform",
                       "--out", str(tmp_path / "o"), design=unstable_design)  # fmt: skip
    assert (
        proc.returncode == 1 and "because the estimate was not finite (divergence)" in proc.stdout
    )
    log = read_log(tmp_path / "o" / "step_uniform" / "run.lcmlog")
    flags = np.array([e.diverged for e in log["SPO_ESTIMATE"]])
    first = int(np.argmax(flags))
    assert flags[first:].all() and not flags[:first].any()
    est = log["SPO_ESTIMATE"][first]
    assert est.utime * 1e-6 == pytest.approx(t_div)
    assert not np.all(np.isfinite(est.x_o + est.z_o))
    assert max(m.utime for m in log["SPO_ERROR"]) < est.utime
    # the firmware's flag: sticky from the first estimate beyond range_x / range_z, which
    # is finite and whose record is written
    fw = np.array([e.fw_diverged for e in log["SPO_ESTIMATE"]])
    fw_first = int(np.argmax(fw))
    assert fw[fw_first:].all() and not fw[:fw_first].any() and fw_first < first
    e_fw = log["SPO_ESTIMATE"][fw_first]
    assert e_fw.utime * 1e-6 == pytest.approx(line["fw_diverged_at_s"])
    assert np.all(np.isfinite(e_fw.x_o + e_fw.z_o))
    assert any(m.utime == e_fw.utime for m in log["SPO_ERROR"])
    info = json.loads(harness.cmd("info", design=unstable_design).stdout)
    rx, rz = info["ranges"]["x"], info["ranges"]["z"]
    assert np.max(np.abs(e_fw.x_o)) > rx or np.max(np.abs(e_fw.z_o)) > rz


def test_recover_on_divergence_restarts_the_estimate_at_each_divergence(
    harness, unstable_design, tmp_path
):
    # The same diverging observer with recover_on_divergence: at each recording
    # instant where the firmware's flag is set, spo_recover restarts the estimate
    # from the configuration's initial one (0: the plant file gives none), so the
    # run never reaches a non-finite estimate and every record is written.
    fast = "tau_miati_f = 0.0035\n"
    text = PROFILES.replace(fast, fast + BEYOND_SLOW_MATI, 1)
    text = text.replace("seed = 11\n", "seed = 11\nrecover_on_divergence = true\n", 1)
    path = scenario(tmp_path, text)
    (line,) = summary_lines(harness, path, "--case", "step_uniform", design=unstable_design)
    assert line["status"] == "ok" and line["diverged"] is False
    assert line["records_written"] == line["records"]
    assert line["divergences"] >= 2
    folder = harness.run_case(path, "step_uniform", tmp_path / "o", design=unstable_design)
    est = read_log(folder / "run.lcmlog")["SPO_ESTIMATE"]
    div = np.array([e.divergences for e in est])
    assert div[-1] == line["divergences"] and np.all(np.diff(div) >= 0)
    restarts = [e for e, d0, d1 in zip(est[1:], div[:-1], div[1:], strict=True) if d1 > d0]
    assert len(restarts) == line["divergences"]
    for e in restarts:
        # recovered at this very instant: the initial estimate, zero innovation
        assert list(e.x_o) == [0.0, 0.0] and list(e.z_o) == [0.0, 0.0]
        assert list(e.yos_held) == list(e.ys_held) and list(e.yof_held) == list(e.yf_held)
    assert not any(e.fw_diverged or e.diverged for e in est)
    assert all(np.all(np.isfinite(list(e.x_o) + list(e.z_o))) for e in est)


def test_a_full_queue_is_the_cause_when_it_is(harness, tmp_path):
    text = (
        (SCENARIOS / "multinode.toml")
        .read_text()
        .replace("record_dt_s = 0.005", "record_dt_s = 0.05")
    )
    path = scenario(tmp_path, text)
    proc = harness.cmd("run", "--scenario", str(path), "--case", "round_robin", "--summary",
                       "--drain", "record", "--duration", "2", design="multinode")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    line = json.loads(proc.stdout)
    assert (
        line["status"].startswith("incomplete: ") and "reception queue overflowed" in line["status"]
    )
    un = line["unwritten"]
    assert un["queue_overflow"] == line["records"] - line["records_written"] > 0
    assert sum(un.values()) == un["queue_overflow"] and line["queue_overflows"] > 0


def test_the_fixed_point_observer_refuses_non_finite_values_and_says_so(harness, tmp_path):
    # Fixed point: the plant overflows to infinity; the observer node refuses
    # those packets before the firmware (it cannot convert them).
    path = scenario(tmp_path, PROFILES.replace("a = 0.3, b = -0.2", "a = 1e308, b = 0.0"))
    (line,) = summary_lines(harness, path, "--case", "ramp_delay", rc=1, build="q")
    assert line["rejected_messages"] > 0
    assert line["unwritten"]["refused_by_observer"] > 0


# ------------------------------------------------------------------ probabilities


@pytest.mark.parametrize("key", ["loss", "duplicate"])
def test_probabilities_are_in_the_documented_range(harness, tmp_path, key):
    docs = " ".join((ROOT / "docs" / "harness.md").read_text().split())
    assert "probabilities (`loss`, `duplicate`) outside [0, 1)" in docs
    for value, ok in ((1.0, False), (-0.1, False), (0.999, True), (0.0, True)):
        text = PROFILES.replace('timing = "uniform"\n', f'timing = "uniform"\n{key} = {value}\n', 1)
        path = scenario(tmp_path, text)
        proc = harness.cmd("run", "--scenario", str(path), "--summary", "--duration", "0.2",
                           "--case", "sine_gauss")  # fmt: skip
        if ok:
            assert proc.returncode in (0, 1), proc.stderr
        else:
            assert f"'network.{key}' must be in [0, 1), got" in one_line_error(proc)


# ------------------------------------------------------------ logs without a header


def strip_run_headers(src, dst):
    out = lcm.EventLog(str(dst), "w", overwrite=True)
    for ev in lcm.EventLog(str(src), "r"):
        if ev.channel != "SPO_RUN":
            out.write_event(ev.timestamp, ev.channel, ev.data)
    out.close()


def test_a_log_without_its_run_header_is_refused_for_replay(harness, tmp_path):
    src = harness.run_case(SCENARIOS / "profiles.toml", "step_uniform", tmp_path / "o",
                           "--duration", "1") / "run.lcmlog"  # fmt: skip
    bare = tmp_path / "bare.lcmlog"
    strip_run_headers(src, bare)
    line = one_line_error(harness.cmd("replay", str(bare)))
    assert f"{bare}: event 0: SPO_PACKET before the log's run header (SPO_RUN phase 0)" in line
    assert "--allow-headerless" in line
    # Replayed anyway when asked: the same estimates (the run started at t0 = 0).
    ok = harness.cmd("replay", str(bare), "--allow-headerless")
    assert ok.returncode == 0 and "max |estimate - logged| = 0.000e+00" in ok.stdout
    # A header is checked wherever it comes; one after the first packet is too late.
    late = tmp_path / "late.lcmlog"
    out = lcm.EventLog(str(late), "w", overwrite=True)
    events = list(lcm.EventLog(str(src), "r"))
    header = next(e for e in events if e.channel == "SPO_RUN")
    rest = [e for e in events if e is not header]
    for ev in [rest[0], header, *rest[1:]]:
        out.write_event(ev.timestamp, ev.channel, ev.data)
    out.close()
    assert "before the log's run header" in one_line_error(harness.cmd("replay", str(late)))


# ------------------------------------------------------------------ packet flood


def test_a_timing_that_would_flood_the_run_is_refused_with_the_number(harness, tmp_path):
    path = scenario(tmp_path, PROFILES.replace("tau_mati_f = 0.007\ntau_miati_f = 0.0035",
                                               "tau_mati_f = 2e-6"))  # fmt: skip
    line = one_line_error(harness.cmd("run", "--scenario", str(path), "--case", "step_uniform"))
    # Uniform timing: fast instants up to 1/tau_miati_f = 1e6 /s plus one per
    # slow instant, slow ones up to 1/0.149 s each with the input packet.
    r_s = 1e6 / 149000
    expect = 1e6 + r_s + 2 * r_s
    assert f"this timing can produce {expect:.6g} packets per simulated second" in line
    assert "more than max_packet_rate = 20000" in line
    # Raised on purpose, it runs (a millisecond of it).
    proc = harness.cmd("run", "--scenario", str(path), "--case", "step_uniform", "--summary",
                       "--duration", "0.001", "--max-packet-rate", "2e6")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["packets"]["fast"] > 500
    # The limit can also be set per network.
    limited = 'timing = "uniform"\nmax_packet_rate = 100.0\n'
    path = scenario(tmp_path, PROFILES.replace('timing = "uniform"\n', limited))
    line = one_line_error(harness.cmd("run", "--scenario", str(path), "--case", "ramp_delay"))
    assert "more than max_packet_rate = 100" in line


# ------------------------------------------------- outputs never eat the inputs


def test_replay_refuses_to_write_over_the_log_it_replays(harness, tmp_path):
    folder = harness.run_case(SCENARIOS / "paper_inputs.toml", "u_100", tmp_path / "r",
                              "--duration", "5")  # fmt: skip
    log = folder / "run.lcmlog"
    recorded = log.read_bytes()
    (tmp_path / "link.lcmlog").symlink_to(log)
    for out in (log, tmp_path / "link.lcmlog", folder / ".." / folder.name / "run.lcmlog"):
        line = one_line_error(harness.cmd("replay", str(log), "--log-out", str(out)))
        assert f"--log-out {out} is the log being replayed; name another file" in line
        assert log.read_bytes() == recorded
    assert not [p for p in folder.iterdir() if p.name.startswith(".")]
    # another file is written, and the replay equals the recording
    proc = harness.cmd("replay", str(log), "--log-out", str(tmp_path / "replay.lcmlog"))
    assert proc.returncode == 0, proc.stderr
    assert "max |estimate - logged| = 0.000e+00" in proc.stdout
    assert (tmp_path / "replay.lcmlog").stat().st_size > 0


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_results_get_the_mode_of_any_new_file_of_the_user(harness, tmp_path, umask):
    # written privately while they are staged (mkdtemp, mkstemp), committed with the
    # mode the user's umask gives every new folder and file
    out = tmp_path / "r"
    args = ["run", "--scenario", str(SCENARIOS / "paper_inputs.toml"), "--case", "u_100",
            "--duration", "2", "--out", str(out)]  # fmt: skip
    proc = subprocess.run([str(harness.exe("paper")), *args], capture_output=True, text=True,
                          check=False, preexec_fn=lambda: os.umask(umask))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert (out / "u_100").stat().st_mode & 0o777 == 0o777 & ~umask
    log = out / "u_100" / "run.lcmlog"
    replayed = tmp_path / "replay.lcmlog"
    proc = subprocess.run([str(harness.exe("paper")), "replay", str(log), "--log-out",
                           str(replayed)], capture_output=True, text=True, check=False,
                          preexec_fn=lambda: os.umask(umask))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert replayed.stat().st_mode & 0o777 == 0o666 & ~umask


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_python_writers_give_the_mode_of_any_new_file_of_the_user(tmp_path, umask):
    from spo_harness.atomic import umask as read_umask
    from spo_harness.atomic import write_bytes_atomic, write_text_atomic

    old = os.umask(umask)
    try:
        assert read_umask() == umask
        write_text_atomic(tmp_path / "a.md", "a\n")
        write_bytes_atomic(tmp_path / "b.parquet", b"b")
    finally:
        os.umask(old)
    for name in ("a.md", "b.parquet"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o666 & ~umask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.md", "b.parquet"]


def test_a_campaign_figure_never_follows_a_planted_link(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from spo_harness.campaign.report import _save

    victim = tmp_path / "victim"
    victim.write_text("mine\n")
    for name in (".fig.png.tmp.png", "fig.png"):
        (tmp_path / name).unlink(missing_ok=True)
        (tmp_path / name).symlink_to(victim)
        fig, ax = plt.subplots()
        ax.plot([0, 1], [0, 1])
        _save(fig, tmp_path / "fig.png")
        assert victim.read_text() == "mine\n"
        assert not (tmp_path / "fig.png").is_symlink()
        assert (tmp_path / "fig.png").read_bytes().startswith(b"\x89PNG")
