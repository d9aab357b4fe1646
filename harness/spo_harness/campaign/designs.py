"""The designs and harness binaries a campaign runs, made when missing and cached.

A campaign with `plants` designs each plant file once per value of its design
axes (eps, flow) with the design tool and builds the harness binaries for it
with harness/Makefile. A design is cached under ``<cache>/designs/<name>-<hash>``,
where the hash covers the derived plant file and the design tool's sources, so
an unchanged plant is never designed twice and a changed design tool designs
again; make decides when a binary is out of date. A campaign with `design`
uses the design `make designs` built and the binaries of `make -C harness all`.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from ..certified import Certificate, certificate_of_binary
from ..paths import BIN_DIR, BUILD, ROOT
from .file import Campaign, CampaignError

DEFAULT_CACHE = BUILD / "campaign-cache"
# The flow the firmware runs when a plant file names none (docs/firmware.md).
DEFAULT_FLOW = "euler"


@dataclass(frozen=True)
class Variant:
    """One design a campaign runs: where it is, its binaries and its certificate."""

    key: str  # directory name; also the binary name's design part
    plant: Path | None
    eps: float
    flow: str
    design_dir: Path
    binaries: dict[str, Path]  # build -> harness binary
    binary_sha256: dict[str, str]
    cert: Certificate

    @property
    def name(self) -> str:
        """The design's own name (design.json `name`), which scenarios must name."""
        return self.cert.design


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _tool_hash() -> str:
    """SHA-256 over the design tool's sources: a design depends on them as much as on its plant."""
    h = hashlib.sha256()
    tool = ROOT / "host_design"
    for p in sorted(tool.rglob("*.py")):
        h.update(p.relative_to(tool).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def derived_plant(plant: Path, eps: float | None, flow: str | None) -> dict[str, Any]:
    """The plant file with the campaign's epsilon and flow laid over it."""
    try:
        doc = tomllib.loads(plant.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise CampaignError(f"cannot read plant file {plant}: {e}") from e
    if eps is not None:
        doc["epsilon"] = eps
    # The default flow is left implicit, so that plant files (and design tools)
    # that know no [firmware] table keep working; any other flow is the design
    # tool's to accept or refuse.
    if flow is not None and flow != DEFAULT_FLOW:
        doc.setdefault("firmware", {})["flow"] = flow
    return doc


@contextlib.contextmanager
def _locked(cache: Path, key: str) -> Any:
    """Holds the cache's lock for one design: two processes that need the same design
    (campaigns side by side, test workers) design and build it once, the second
    waiting for the first and then finding it made."""
    locks = cache / "locks"
    locks.mkdir(parents=True, exist_ok=True)
    with (locks / key).open("a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _key(plant_doc: dict[str, Any], tool: str) -> tuple[str, str]:
    """The plant file's text and its cache key: its name and a digest of the text and tool."""
    text = tomli_w.dumps(plant_doc)
    digest = hashlib.sha256((tool + "\0" + text).encode()).hexdigest()[:16]
    name = str(plant_doc.get("name", "plant")).lower()
    return text, "".join(c if c.isalnum() or c in "_-" else "_" for c in name) + "-" + digest


def _design(plant_doc: dict[str, Any], where: str, cache: Path, tool: str) -> Path:
    text, key = _key(plant_doc, tool)
    final = cache / "designs" / key
    with _locked(cache, key):
        if (final / "design.json").is_file() and (final / "firmware" / "spo_design.c").is_file():
            return final
        return _design_into(text, where, cache, key, final)


def _design_into(text: str, where: str, cache: Path, key: str, final: Path) -> Path:
    (cache / "designs").mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{key}.", dir=cache / "designs") as tmp:
        plant_file = Path(tmp) / "plant.toml"
        plant_file.write_text(text)
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "host_design",
                "design",
                str(plant_file),
                "--out",
                str(Path(tmp) / "out"),
                "--quiet",
            ],
            capture_output=True,
            text=True,
            check=False,
        )
        if proc.returncode != 0:
            last = (proc.stderr.strip().splitlines() or ["(no message)"])[-1]
            raise CampaignError(f"the design of {where} failed: {last}")
        shutil.copy2(plant_file, Path(tmp) / "out" / "plant.toml")
        if final.exists():
            shutil.rmtree(final)
        os.replace(Path(tmp) / "out", final)
    return final


def build_harness(key: str, design_root: Path, bin_dir: Path, builds: list[str]) -> dict[str, Path]:
    """Harness binaries (build -> path) for the design `design_root/key`, through
    harness/Makefile: only that design's objects are compiled, the common ones are reused.

    Raises
    ------
    CampaignError
        The build failed (its last line of stderr).
    """
    bins = {b: bin_dir / f"spo-harness-{key}-{b}" for b in builds}
    with _locked(bin_dir.parent, f"build-{key}"):
        _make_binaries(key, design_root, bin_dir, bins)
    return bins


def _make_binaries(key: str, design_root: Path, bin_dir: Path, bins: dict[str, Path]) -> None:
    proc = subprocess.run(
        [
            "make",
            "-s",
            "-j2",
            "-C",
            str(ROOT / "harness"),
            f"DESIGNS={key}",
            f"DESIGN_ROOT={design_root}",
            f"BIN={bin_dir}",
            *map(str, bins.values()),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise CampaignError(f"building the harness for design {key} failed: {last}")


def design_and_build(
    plant_doc: dict[str, Any], builds: list[str], cache: Path = DEFAULT_CACHE
) -> tuple[Path, dict[str, Path]]:
    """One plant (as a parsed plant file) designed and its harness binaries built, each
    once per content: the design folder and the binaries (build -> path) in the cache.

    Raises
    ------
    CampaignError
        The design tool refused the plant, or the build failed.
    """
    ddir = _design(plant_doc, str(plant_doc.get("name", "plant")), cache, _tool_hash())
    return ddir, build_harness(ddir.name, cache / "designs", cache / "bin", builds)


def _variant(
    key: str, plant: Path | None, eps: float, flow: str, ddir: Path, bins: dict[str, Path]
) -> Variant:
    for b in bins.values():
        if not b.is_file():
            raise CampaignError(
                f"{b} does not exist; build it with `make designs` then `make -C harness all`"
            )
    cert = certificate_of_binary(next(iter(bins.values())))
    return Variant(
        key, plant, eps, flow, ddir, bins, {b: file_sha256(p) for b, p in bins.items()}, cert
    )


def prepare(
    campaign: Campaign, cache: Path = DEFAULT_CACHE
) -> dict[tuple[int, float | None, str | None], Variant]:
    """Every design of the campaign, made, built and checked before any run starts.

    Parameters
    ----------
    campaign : Campaign
        The campaign; its `design` or `plants` and its `eps`, `flow` and `build` axes.
    cache : Path
        Where designs (``designs/<name>-<hash>``) and binaries (``bin/``) are kept.

    Returns
    -------
    dict
        (plant index, eps, flow) -> Variant; eps and flow are None where the
        campaign has no such axis (and the key is (0, None, None) for `design`).

    Raises
    ------
    CampaignError
        A design the tool refuses (its message), a build that fails, a binary
        that is missing, or a design.json that changed since its binary was built.
    """
    builds = list(a.values) if (a := campaign.axis("build")) else ["f32"]
    if campaign.design is not None:
        ddir = BUILD / "design" / campaign.design
        bins = {b: BIN_DIR / f"spo-harness-{campaign.design}-{b}" for b in builds}
        v = _variant(campaign.design, None, float("nan"), DEFAULT_FLOW, ddir, bins)
        return {(0, None, None): v}
    eps_values = list(a.values) if (a := campaign.axis("eps")) else [None]
    flows = list(a.values) if (a := campaign.axis("flow")) else [None]
    tool = _tool_hash()
    designed = []
    # Every design first, so that one the tool refuses stops the campaign before any build.
    for i, plant in enumerate(campaign.plants):
        for eps in eps_values:
            for flow in flows:
                doc = derived_plant(plant, eps, flow)
                where = f"{plant.name}" + (f" (eps = {eps:g})" if eps is not None else "")
                where += f" (flow = {flow})" if flow is not None else ""
                designed.append((i, eps, flow, plant, doc, _design(doc, where, cache, tool)))
    out: dict[tuple[int, float | None, str | None], Variant] = {}
    for i, eps, flow, plant, doc, ddir in designed:
        bins = build_harness(ddir.name, cache / "designs", cache / "bin", builds)
        out[(i, eps, flow)] = _variant(
            ddir.name, plant, float(doc["epsilon"]), flow or DEFAULT_FLOW, ddir, bins
        )
    return out
