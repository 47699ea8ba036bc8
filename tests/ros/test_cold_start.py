"""`make demo`'s swarm on a machine that never ran the project: an empty native-code cache and a
fresh HOME. Every episode must be solved, as on a warm machine.

On 2026-12-22 a new machine's first demo solved nothing: the six policy nodes compiled the fused
kernels at once inside their first forward pass, after reporting ready, and the sim dropped
every robot before the library appeared; the episodes then played with no robot in play and the
demo exited 0.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
EPISODES = 5


def test_the_demo_on_an_empty_cache_solves_every_episode(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    cache, home = tmp_path / "cache", tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in ros_env.items() if k != "XDG_CACHE_HOME"}
    env.update(HOME=str(home), SPSP_CACHE_DIR=str(cache), MPLCONFIGDIR=str(tmp_path / "mpl"))
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "spsp_bringup.demo",
            "--episodes",
            str(EPISODES),
            "--out",
            str(tmp_path / "demo"),
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=420,
    )
    out = done.stdout + done.stderr
    assert done.returncode == 0, out[-6000:]
    # cold indeed: the sim built its assignment solver into the empty cache; the policy nodes
    # (a batch of one: traced plain ops, spsp_policy.inference) need no kernels
    assert list(cache.glob("spsp_assignment_*.so")), f"nothing was built in {cache}"
    assert not list(cache.glob("spsp_fused_*.so")), "a policy node built the fused kernels"
    assert "treated as gone" not in out, out[-6000:]
    solved = re.findall(r"^episode (\d+): S=(\d)", done.stdout, flags=re.MULTILINE)
    assert solved == [(str(k), "1") for k in range(1, EPISODES + 1)], out[-6000:]
    assert f"swarm: {EPISODES} episodes, S% 100.0" in done.stdout, out[-6000:]
    assert ", 0 robot-ticks without their robot" in done.stdout, out[-6000:]
