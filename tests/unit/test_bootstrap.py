"""tools/bootstrap.sh repairs a venv that a stopped set-up left without pip."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_a_venv_without_pip_is_made_again(tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    # what `python -m venv` leaves when stopped before it installs pip
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    env = {**os.environ, "SPSP_VENV": str(venv), "PYTHON": sys.executable}
    done = subprocess.run([str(ROOT / "tools" / "bootstrap.sh"), "venv"], env=env,
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "has no pip" in done.stderr
    pip = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "--version"],
                         capture_output=True, text=True)  # fmt: skip
    assert pip.returncode == 0, pip.stderr
    again = subprocess.run([str(ROOT / "tools" / "bootstrap.sh"), "venv"], env=env,
                           capture_output=True, text=True, timeout=300)  # fmt: skip
    assert again.returncode == 0 and "venv" not in again.stderr, again.stderr
