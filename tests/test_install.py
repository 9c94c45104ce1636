"""`pip install .` (not editable) works from any directory: the MJCF, the scenarios and the
budgets ship as package data, and the entry point prints its version."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_a_wheel_install_runs_from_another_directory(tmp_path):
    src = tmp_path / "src"  # build from a copy: pip builds in-tree and would leave build/ behind
    shutil.copytree(ROOT / "mjspace", src / "mjspace", ignore=shutil.ignore_patterns("__pycache__"))
    for f in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / f, src / f)
    wheels, site, elsewhere = tmp_path / "wheels", tmp_path / "site", tmp_path / "elsewhere"
    elsewhere.mkdir()
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "-w", str(wheels), str(src)], check=True, timeout=600)
    (wheel,) = wheels.glob("mjspace-*.whl")
    subprocess.run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)], check=True, timeout=600)
    shutil.rmtree(src)  # nothing may come from the source tree
    env = {**os.environ, "PYTHONPATH": str(site)}
    exe = site / "bin" / "mjspace"

    def run(*args):
        return subprocess.run([sys.executable, str(exe), *args], cwd=elsewhere, env=env, capture_output=True,
                              text=True, timeout=600)

    r = subprocess.run([sys.executable, "-c", "import mjspace.sim.plant as p; print(p.__file__, p.DEFAULT_MODEL)"],
                       cwd=elsewhere, env=env, capture_output=True, text=True, check=True)
    assert r.stdout.startswith(str(site)), r.stdout  # the installed copy, not the checkout
    v = run("--version")
    assert v.returncode == 0 and v.stdout.strip() == "mjspace 0.1.0"
    r = run("run", "circle", "--duration", "1", "--no-rerun", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "verdict: PASS" in r.stdout
    (run_dir,) = (elsewhere / "runs").iterdir()
    assert run("validate", str(run_dir)).returncode == 0


def test_the_repository_keeps_its_top_level_layout():
    """The layout the users fixed: pyproject.toml, mjcf/, mjspace/, runs/, tests/, README.md, .ci/.
    mjcf/ is the packaged robots' MJCF (a link to mjspace/robot/mjcf/, which ships in the wheel),
    so `mjcf/scene.xml` is the file every run loads, not a copy that could drift from it."""
    for name in ("pyproject.toml", "README.md", ".ci/run"):
        assert (ROOT / name).is_file(), name
    for name in ("mjcf", "mjspace", "runs", "tests"):
        assert (ROOT / name).is_dir(), name
    from mjspace.sim.mjcf import MJCF_DIR, SCENE_FILE
    from mjspace.sim.plant import DEFAULT_MODEL

    assert (ROOT / "mjcf").resolve() == MJCF_DIR.resolve()
    assert (ROOT / "mjcf" / SCENE_FILE).resolve() == DEFAULT_MODEL.resolve()
