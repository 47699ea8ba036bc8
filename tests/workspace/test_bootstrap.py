"""tools/bootstrap.sh rebuilds exactly what changed, on a copy of the workspace, and repairs a
venv that a stopped set-up left without pip.

The copy reuses this checkout's venv (SPSP_VENV), so no dependency is installed again; the colcon
builds are real.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

# one worker runs the whole file under `pytest -n`: its tests share one copy of the workspace
pytestmark = pytest.mark.xdist_group("test_bootstrap")

ROOT = Path(__file__).resolve().parents[2]
VENV = Path(os.environ.get("VIRTUAL_ENV", ROOT / ".venv"))


def bootstrap(workspace: Path, **env_vars: str) -> str:
    """Runs the copy's bootstrap; returns what it logged."""
    env = {
        k: v for k, v in os.environ.items() if k not in ("AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH")
    }
    env.update(SPSP_VENV=str(VENV), **env_vars)
    done = subprocess.run(
        ["tools/bootstrap.sh"], cwd=workspace, env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return done.stderr


def run_bootstrap(workspace: Path) -> list[str]:
    """Runs the copy's bootstrap; returns the packages it said it rebuilt."""
    match = re.search(r"colcon build: (.*) \(and what depends on them\)", bootstrap(workspace))
    return sorted(match[1].split()) if match else []


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not (VENV / ".spsp-requirements").exists():
        pytest.fail(f"run tools/bootstrap.sh first: no bootstrapped venv at {VENV}")
    copy = tmp_path_factory.mktemp("ws")
    for name in ("tools", "cmake", "src"):
        shutil.copytree(ROOT / name, copy / name, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("requirements.txt", "colcon.meta"):
        shutil.copy2(ROOT / name, copy / name)
    return copy


def test_first_run_builds_every_package_and_second_run_nothing(workspace: Path) -> None:
    packages = sorted(p.parent.name for p in (workspace / "src").glob("*/package.xml"))
    assert run_bootstrap(workspace) == packages
    assert (workspace / "install/spsp_msgs/share/spsp_msgs/msg/RobotState.msg").exists()
    assert run_bootstrap(workspace) == []


def test_a_changed_package_is_rebuilt_alone(workspace: Path) -> None:
    run_bootstrap(workspace)
    setup_cfg = workspace / "src/spsp_bridge/setup.cfg"
    setup_cfg.write_text(setup_cfg.read_text() + "\n# touched by the test\n")
    assert run_bootstrap(workspace) == ["spsp_bridge"]
    assert run_bootstrap(workspace) == []


def test_the_native_libraries_are_built_into_an_empty_cache_once(
    workspace: Path, tmp_path: Path
) -> None:
    """A new machine's cache is empty: the bootstrap fills it, so that no process compiles C
    in the middle of a run; with nothing changed it does not look again."""
    cache = tmp_path / "cache"
    first = bootstrap(workspace, SPSP_CACHE_DIR=str(cache))
    assert "building native libraries" in first, first
    assert list(cache.glob("spsp_assignment_*.so")) and list(cache.glob("spsp_fused_*.so")), first
    assert "building native libraries" not in bootstrap(workspace, SPSP_CACHE_DIR=str(cache))
    for library in cache.glob("*.so"):  # a cache emptied since: filled again
        library.unlink()
    assert "building native libraries" in bootstrap(workspace, SPSP_CACHE_DIR=str(cache))
    assert list(cache.glob("spsp_fused_*.so"))


def bootstrap_venv(env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """`tools/bootstrap.sh venv`: the venv step alone, so nothing is installed."""
    return subprocess.run(
        [str(ROOT / "tools" / "bootstrap.sh"), "venv"],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_a_venv_without_pip_is_made_again(tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    # what `python -m venv` leaves when stopped before it installs pip
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    env = {**os.environ, "SPSP_VENV": str(venv), "PYTHON": sys.executable}
    done = bootstrap_venv(env)
    assert done.returncode == 0, done.stderr
    assert "has no pip" in done.stderr
    pip = subprocess.run(
        [str(venv / "bin" / "python"), "-m", "pip", "--version"], capture_output=True, text=True
    )
    assert pip.returncode == 0, pip.stderr
    again = bootstrap_venv(env)
    assert again.returncode == 0 and "venv" not in again.stderr, again.stderr
