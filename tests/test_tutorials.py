"""The documentation: every tutorial script runs on its CI budget, and the site builds with --strict."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TUTORIALS = sorted((ROOT / "docs" / "tutorials").glob("*.py"))
EXPECT = {
    "01_first_environment": ["success: True", "video:"],
    "02_evaluate_kite": ["kite on KITE/CubePick-AllegroHand-v0 from Gripper", "checkpoint sha256:"],
    "03_your_own_robot": ["robot: ThreeFingerHand", "kite zero-shot on ThreeFingerHand"],
    "04_your_own_agent": ["filed:", "index.html"],
    "05_matrix_on_ray": ["42 cells, 42 episodes on Ray"],
}


def test_there_are_the_five_tutorials():
    assert [p.stem for p in TUTORIALS] == sorted(EXPECT)


@pytest.mark.parametrize("script", TUTORIALS, ids=[p.stem for p in TUTORIALS])
def test_tutorial_runs_on_its_ci_budget(script, tmp_path):
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), KITE_DATA_DIR=str(tmp_path / "data"))
    done = subprocess.run([sys.executable, str(script), "--quick", "--out", str(tmp_path / "out")], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    for line in EXPECT[script.stem]:
        assert line in done.stdout, f"{script.name} did not print {line!r}:\n{done.stdout[-2000:]}"


@pytest.mark.skipif(shutil.which("mkdocs") is None and not (Path(sys.executable).parent / "mkdocs").exists(),
                    reason="mkdocs is not installed (pip install -e '.[docs]')")
def test_docs_site_builds_strict(tmp_path):
    mkdocs = shutil.which("mkdocs") or str(Path(sys.executable).parent / "mkdocs")
    done = subprocess.run([mkdocs, "build", "--strict", "--site-dir", str(tmp_path / "site")], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-4000:]
    assert (tmp_path / "site" / "index.html").exists() and (tmp_path / "site" / "api" / "index.html").exists()
