"""Two clones on one machine share the heavy environment but each runs its own code and writes its own runs/."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow

PROBE = "import repro, repro.config as c; print(repro.__file__); print(c.runs_dir())"


def _run(cmd: list[str], cwd: Path) -> str:
    # as a user would run it: no REPRO_* overrides of where the clone and its outputs are, and no PYTHONPATH that
    # puts another clone's code first (a test run as `PYTHONPATH=<clone> python -m pytest` sets one)
    unset = ("REPRO_RUNS_DIR", "REPRO_ROOT", "REPRO_CONF_DIR", "PYTHONPATH")
    env = {k: v for k, v in os.environ.items() if k not in unset}
    out = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, f"{' '.join(cmd)} in {cwd}:\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out.stdout


@pytest.fixture(scope="module")
def shared_venv() -> Path:
    if shutil.which("git") is None or shutil.which("make") is None:
        pytest.skip("needs git and make")
    venv = Path(_run(["make", "-s", "--no-print-directory", "venv-path"], REPO).strip())
    if not (venv / ".complete").is_file():
        pytest.skip(f"the shared environment {venv} is not built (make setup builds it; too slow for a test)")
    return venv


def test_two_clones_run_their_own_code_over_one_shared_environment(tmp_path: Path, shared_venv: Path):
    clones = [tmp_path / "a", tmp_path / "b"]
    for clone in clones:
        _run(["git", "clone", "-q", str(REPO), str(clone)], tmp_path)
        _run(["make", "setup"], clone)
    _run(["make", "setup"], clones[0])  # again after b's: a no-op that must not repoint anything
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    for clone in clones:
        venv = clone / ".venv"
        assert venv.is_dir() and not venv.is_symlink()
        module, runs = _run([str(venv / "bin" / "python"), "-c", PROBE], elsewhere).split()
        assert Path(module) == clone / "repro" / "__init__.py"
        assert Path(runs) == clone / "runs"
        # the console script and the tools run this clone's interpreter, over the shared packages
        cfg = _run([str(venv / "bin" / "repro"), "train", "--cfg"], elsewhere)
        assert f"sqlite:///{clone}/runs/mlflow.db" in cfg
        for tool in ("pytest", "ruff", "mlflow"):
            assert (venv / "bin" / tool).exists(), tool
        first = (venv / "bin" / "pytest").read_text().splitlines()[0]
        assert first == f"#!{venv}/bin/python"
    assert (shared_venv / ".complete").is_file()  # the shared environment was reused, not rebuilt
