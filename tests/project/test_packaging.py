"""A non-editable install works: the wheel ships the MJCF and the entry points resolve.

The wheel is built from a copy of the sources (so no build/ lands in the checkout), unpacked
as pip would install it, and imported from outside the source tree.
"""

from __future__ import annotations

import configparser
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

from tests.helpers import ROOT

SCRIPTS = {
    "kuka-train", "kuka-sweep", "kuka-report", "kuka-transfer", "kuka-evaluate", "kuka-rollout", "kuka-export",
    "kuka-bench", "kuka-dose",
}  # fmt: skip


def test_wheel_ships_the_mjcf_and_entry_points(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "kuka_mjx", "sweeps", "assets"):
        copy = shutil.copytree if (ROOT / name).is_dir() else shutil.copy
        copy(
            ROOT / name,
            src / name,
            **({"ignore": shutil.ignore_patterns("__pycache__")} if copy is shutil.copytree else {}),
        )
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path / "wheel"), str(src)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = (tmp_path / "wheel").glob("kuka_mjx-*.whl")
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)  # a pure-python wheel installs by unpacking

    entry = configparser.ConfigParser()
    entry.read(next(site.glob("kuka_mjx-*.dist-info")) / "entry_points.txt")
    scripts = dict(entry["console_scripts"])
    assert set(scripts) == SCRIPTS
    targets = "; ".join(
        f"getattr(importlib.import_module('{t.split(':')[0]}'), '{t.split(':')[1]}')" for t in scripts.values()
    )
    code = (
        "import importlib, kuka_mjx; from kuka_mjx.envs import reach; "
        f"{targets}; print(kuka_mjx.__file__); print(reach.ASSET); print(reach.load_model().nq)"
    )
    # Run from an empty folder with only the unpacked wheel on the path (it comes before the
    # venv's editable-install finder), so nothing can be found through the checkout.
    work = tmp_path / "elsewhere"
    work.mkdir()
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=work, capture_output=True, text=True, env={"PYTHONPATH": str(site)}
    )
    assert out.returncode == 0, out.stderr[-2000:]
    module, asset, nq = out.stdout.split()
    assert Path(module).is_relative_to(site) and Path(asset).is_relative_to(site)
    assert Path(asset).name == "iiwa14_reach.xml" and nq == "7"


def test_every_package_in_the_source_tree_is_listed_for_the_wheel():
    """pyproject.toml lists its packages by name: a new folder (agents/<name>/) left out of that
    list would be missing from every non-editable install."""
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for top in ("kuka_mjx", "sweeps")
        for p in (ROOT / top).rglob("__init__.py")
    }
    assert found <= listed, f"not in pyproject.toml's packages: {sorted(found - listed)}"
