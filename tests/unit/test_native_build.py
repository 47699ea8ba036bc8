"""The native libraries on an empty cache: processes that start at once build one library, not
one each, and every one of them loads it; a compiler that fails leaves no file behind."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from spsp_sim import native

ROOT = Path(__file__).resolve().parents[2]
SOURCE = Path(native.__file__).with_name("_assignment.c")
PROCESSES = 4

# each process loads the library through compile_library, as a policy node's first use does
LOAD = f"""
import sys
from pathlib import Path
from spsp_sim.native import compile_library
lib, complaint = compile_library(Path({str(SOURCE)!r}), "lock_test", [["-O2"]])
sys.exit(0 if lib is not None and hasattr(lib, "spsp_batched_assignment") else 1)
"""


def counting_compiler(tmp_path: Path, log: Path, fail: bool = False) -> Path:
    """A C compiler that logs each call (and sleeps, so that the processes overlap)."""
    script = tmp_path / "cc"
    real = "exit 1" if fail else 'exec cc "$@"'
    script.write_text(f"#!/bin/sh\necho call >> {log}\nsleep 1\n{real}\n")
    script.chmod(0o755)
    return script


def start_loaders(tmp_path: Path, compiler: Path) -> list[subprocess.Popen]:
    env = {**os.environ, "CC": str(compiler), "SPSP_CACHE_DIR": str(tmp_path / "cache")}
    return [subprocess.Popen([sys.executable, "-c", LOAD], env=env) for _ in range(PROCESSES)]


@pytest.mark.skipif(not native.shutil.which("cc"), reason="no C compiler")
def test_processes_that_start_at_once_build_the_library_once(tmp_path: Path) -> None:
    log = tmp_path / "calls"
    loaders = start_loaders(tmp_path, counting_compiler(tmp_path, log))
    codes = [p.wait(timeout=120) for p in loaders]
    assert codes == [0] * PROCESSES  # every process loaded the library
    assert log.read_text().count("call") == 1  # and one compiled it
    built = sorted(p.name for p in (tmp_path / "cache").iterdir() if p.suffix == ".so")
    assert len(built) == 1, built


def test_a_failing_compiler_leaves_no_library_file(tmp_path: Path) -> None:
    log = tmp_path / "calls"
    loaders = start_loaders(tmp_path, counting_compiler(tmp_path, log, fail=True))
    assert [p.wait(timeout=120) for p in loaders] == [1] * PROCESSES
    assert not [p for p in (tmp_path / "cache").rglob("*") if p.suffix == ".so"]


@pytest.mark.skipif(not native.shutil.which("cc"), reason="no C compiler")
@pytest.mark.parametrize("name", ["spsp-food-6", "transfer-wolves-6-2"])
def test_a_policy_warm_up_builds_the_kernels_before_the_first_tick(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, name: str
) -> None:
    """A policy process's warm-up (run before it reports ready) makes what its ticks need, so
    that its first tick does not: a policy node's encoder trace (it needs no kernels: a robot's
    computer needs no C compiler), a container's fused kernels, built into an empty cache."""
    from spsp_policy import fused
    from spsp_policy.deployment import warm_up
    from spsp_policy.inference import traced_encoder
    from spsp_policy.policy_io import load_policy
    from spsp_sim import constants as C

    net, record = load_policy(ROOT / "weights" / f"{name}.safetensors")
    role = C.ROLE_WOLF if record["task"]["name"] == "wolves" else C.ROLE_SHEEP
    monkeypatch.setenv("SPSP_CACHE_DIR", str(tmp_path))
    fused.library.cache_clear()
    try:
        # a policy_node: its batch-one encoder is a trace of plain ops, made now; no kernels
        assert warm_up(net, record["task"], role) > 0
        assert traced_encoder(net).traced_layouts == 1
        assert not list(tmp_path.glob("spsp_fused_*.so"))
        # a policy_container: its batched passes run the kernels, built now into the cache
        assert warm_up(net, record["task"], role, batched=True) > 0
        assert fused.library.cache_info().currsize == 1  # the kernels were asked for
        assert list(tmp_path.glob("spsp_fused_*.so"))  # and built into the empty cache
    finally:
        monkeypatch.undo()
        fused.library.cache_clear()
