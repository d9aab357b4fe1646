"""Hostile files and output directories (issue "inputs that lie", host_design part):
special files refused without blocking, --out written all or nothing, no link followed."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import host_design.outputs.files as files_mod
from host_design import OutputError
from host_design.cli import main
from host_design.plant.plant_file import MAX_FILE_BYTES

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "host_design" / "examples" / "paper.toml"


def _cli(*args: str, cwd: Path | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "host_design", "design", *args, "--quiet"],
        capture_output=True, text=True, cwd=cwd or ROOT, timeout=timeout, check=False,
    )  # fmt: skip


def _tree(root: Path) -> dict[str, bytes | str]:
    """Every entry under root: file bytes, or the target of a link, or "dir"."""
    out: dict[str, bytes | str] = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        if p.is_symlink():
            out[rel] = "-> " + os.readlink(p)
        elif p.is_dir():
            out[rel] = "dir"
        else:
            out[rel] = p.read_bytes()
    return out


def test_fifo_without_a_writer_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "plant.toml"
    os.mkfifo(fifo)
    proc = _cli(str(fifo), "--out", str(tmp_path / "out"), timeout=30)
    assert proc.returncode == 2
    assert proc.stderr == f"host_design: error: plant file: {fifo}: is a FIFO, not a regular file\n"
    assert not (tmp_path / "out").exists()


def test_a_device_is_refused_without_reading_it(tmp_path):
    proc = _cli("/dev/zero", "--out", str(tmp_path / "out"), timeout=30)
    assert proc.returncode == 2
    expect = (
        "host_design: error: plant file: /dev/zero: is a character device, not a regular file\n"
    )
    assert proc.stderr == expect


def test_a_link_to_a_device_is_refused_too(tmp_path):
    (tmp_path / "plant.toml").symlink_to("/dev/zero")
    rc = main(["design", str(tmp_path / "plant.toml"), "--out", str(tmp_path / "o")])
    assert rc == 2


def test_oversized_plant_file_is_refused(tmp_path, capsys):
    big = tmp_path / "plant.toml"
    big.write_bytes(PAPER.read_bytes() + b"#" * MAX_FILE_BYTES)
    rc = main(["design", str(big), "--out", str(tmp_path / "o")])
    size = big.stat().st_size
    assert rc == 2
    assert capsys.readouterr().err == (
        f"host_design: error: plant file: {big}: is {size} bytes, more than a plant file's "
        f"{MAX_FILE_BYTES}\n"
    )


def test_empty_out_is_refused_and_nothing_is_written(tmp_path, paper_plain):
    before = _tree(tmp_path)
    proc = _cli(str(PAPER), "--out", "", cwd=tmp_path)
    assert (proc.returncode, proc.stderr) == (
        2,
        "host_design: error: --out: must be a non-empty path\n",
    )
    assert _tree(tmp_path) == before
    with pytest.raises(OutputError, match="non-empty"):
        paper_plain["design"].write("")


@pytest.fixture(scope="module")
def paper_files(paper) -> dict[str, bytes]:
    return paper["design"].files()  # with the measured conservatism, as the command line


@pytest.mark.slow
def test_links_inside_out_are_not_followed(tmp_path, paper_files, cli_paper_design):
    out = tmp_path / "out"
    files_mod.write_tree(paper_files, out)
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (out / "design.json").unlink()
    (out / "design.json").symlink_to(victim)
    os.rename(out / "firmware", tmp_path / "old_firmware")
    (out / "firmware").symlink_to(elsewhere, target_is_directory=True)
    assert main(["design", str(PAPER), "--out", str(out), "--quiet"]) == 0
    assert victim.read_text() == "precious\n"
    assert list(elsewhere.iterdir()) == []
    assert not (out / "design.json").is_symlink() and not (out / "firmware").is_symlink()
    assert (out / "design.json").read_bytes() == paper_files["design.json"]
    assert (out / "firmware" / "spo_design.h").read_bytes() == paper_files["firmware/spo_design.h"]


def test_out_that_is_a_link_is_refused(tmp_path, capsys):
    target = tmp_path / "real"
    target.mkdir()
    (target / "keep.txt").write_text("x")
    link = tmp_path / "out"
    link.symlink_to(target, target_is_directory=True)
    assert main(["design", str(PAPER), "--out", str(link), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert (
        err == f"host_design: error: --out {link}: is a symbolic link; name the directory itself\n"
    )
    assert _tree(target) == {"keep.txt": b"x"}


def test_out_holding_other_files_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["design", str(PAPER), "--out", str(out), "--quiet"]) == 2
    assert capsys.readouterr().err == (
        f"host_design: error: --out {out}: holds 'notes.txt', which the design tool did not "
        "write; choose a new or empty directory\n"
    )
    assert _tree(out) == {"notes.txt": b"mine"}


def _refuse_before_designing(tmp_path: Path, case: str) -> tuple[Path, list[str]]:
    """An unusable --out of the kind ``case`` under tmp_path; the extra arguments."""
    out = tmp_path / "out"
    if case == "a link":
        (tmp_path / "real").mkdir()
        out.symlink_to(tmp_path / "real", target_is_directory=True)
    elif case == "foreign files":
        out.mkdir()
        (out / "notes.txt").write_text("mine")
    elif case == "a file":
        out.write_text("x")
    elif case == "under a file":
        (tmp_path / "f").write_text("x")
        out = tmp_path / "f" / "a" / "out"
    elif case == "procfs":  # no directory can be created there, even by root
        out = Path("/proc/spo-host-design-test/out")
    else:  # a design's figure, which a run without the conservatism would not write
        out.mkdir()
        for name in ("design.json", "report.md", "conservatism.png"):
            (out / name).write_text("older")
        return out, ["--no-conservatism"]
    return out, []


@pytest.mark.parametrize(
    "case",
    ["a link", "foreign files", "a file", "under a file", "procfs", "figure, no conservatism"],
)
def test_an_unusable_out_is_refused_before_the_design_is_computed(
    tmp_path, monkeypatch, capsys, case
):
    """The command line refuses --out with the very message of the final write, exit 2,
    without computing the design (seconds, most of a minute for a search) first."""
    import host_design.cli as cli

    def no_design(*_args: object, **_kwargs: object) -> None:
        raise AssertionError("the design was computed before --out was checked")

    monkeypatch.setattr(cli, "design", no_design)
    out, extra = _refuse_before_designing(tmp_path, case)
    before = _tree(tmp_path)
    rc = main(["design", str(PAPER), "--out", str(out), "--quiet", *extra])
    err = capsys.readouterr().err
    assert _tree(tmp_path) == before  # nothing created, not even out's parents
    entries = ["design.json", "report.md", "firmware/spo_design.h", "harness/spo_model.h"]
    entries += [] if extra else ["conservatism.png"]
    with pytest.raises(OutputError) as final:  # what writing the files would say
        files_mod.write_tree(dict.fromkeys(entries, b""), out)
    assert (rc, err) == (2, f"host_design: error: {final.value}\n")


@pytest.mark.slow
def test_the_cli_checks_out_for_what_a_design_writes(paper, paper_plain):
    """The entries --out is checked for before the design are those a design writes: the
    figure exactly when the conservatism is measured."""
    import host_design.cli as cli
    from host_design.analysis.conservatism import FIGURE_NAME

    def top(files: dict[str, bytes]) -> set[str]:
        return {rel.split("/", 1)[0] for rel in files}

    assert cli._FIGURE_ENTRY == FIGURE_NAME
    assert top(paper["design"].files()) == {*cli._OUTPUT_ENTRIES, cli._FIGURE_ENTRY}
    assert top(paper_plain["design"].files()) == set(cli._OUTPUT_ENTRIES)


@pytest.mark.slow
@pytest.mark.parametrize("where", ["third file", "exchange"])
def test_a_failure_mid_write_leaves_the_old_out_exactly_as_it_was(
    tmp_path, monkeypatch, capsys, paper_files, cli_paper_design, where
):
    out = tmp_path / "out"
    old = {k: v.replace(b"paper", b"older") for k, v in paper_files.items()}
    files_mod.write_tree(old, out)
    before = _tree(out)
    stat_before = {p: os.lstat(out / p).st_ino for p in before}
    if where == "third file":
        real, calls = files_mod._write_file, []

        def full_disk(path: Path, data: bytes) -> None:
            calls.append(path)
            if len(calls) == 3:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
            real(path, data)

        monkeypatch.setattr(files_mod, "_write_file", full_disk)
    else:

        def no_exchange(a: str, b: str) -> bool:
            raise OSError(errno.EIO, os.strerror(errno.EIO), b)

        monkeypatch.setattr(files_mod, "_exchange", no_exchange)
    assert main(["design", str(PAPER), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    reason = "No space left on device" if where == "third file" else "Input/output error"
    assert err == f"host_design: error: --out {out}: {reason}; {out} is unchanged\n"
    assert _tree(out) == before
    assert {p: os.lstat(out / p).st_ino for p in before} == stat_before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temporary left


def test_a_new_out_and_its_parents_are_created(tmp_path, paper_files):
    out = tmp_path / "a" / "b" / "out"
    files_mod.write_tree(paper_files, out)
    assert {k: v for k, v in _tree(out).items() if v != "dir"} == paper_files
    mask = os.umask(0)
    os.umask(mask)
    assert (out.stat().st_mode & 0o777) == (0o777 & ~mask)


def test_writers_side_by_side_each_leave_a_whole_design(tmp_path, paper_files):
    out = tmp_path / "out"
    errors: list[BaseException] = []

    def write() -> None:
        try:
            for _ in range(5):
                files_mod.write_tree(paper_files, out)
        except BaseException as exc:  # collected for the assertion below
            errors.append(exc)

    threads = [threading.Thread(target=write) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert {k: v for k, v in _tree(out).items() if v != "dir"} == paper_files
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.slow
@pytest.mark.parametrize("after", ["solvers loaded", "mid-design"])
def test_ctrl_c_during_a_design_is_one_line_exit_130_and_writes_nothing(tmp_path, after):
    """Even inside a solve, whose solver would take SIGINT for itself (host_design.__main__)."""
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "host_design", "design",
         str(ROOT / "host_design" / "examples" / "multinode.toml"), "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        # as from a terminal, also when the tests run as a shell's background
        # job, which inherits SIGINT ignored
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    maps = Path(f"/proc/{proc.pid}/maps")
    # the solvers are imported just before the design starts (host_design.cli)
    while proc.poll() is None and "clarabel" not in maps.read_text():
        time.sleep(0.02)
    time.sleep(0.1 if after == "solvers loaded" else 3.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err == "host_design: interrupted\n"
    assert not out.exists()
