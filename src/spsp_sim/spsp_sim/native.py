"""Small C libraries compiled with the system compiler and cached.

The food reward's Hungarian solver (`assignment`) and the networks' fused kernels
(`spsp_policy.fused`) are plain C called through ctypes: no torch headers, a few seconds to
build. Libraries are cached under $SPSP_CACHE_DIR (default ~/.cache/spsp), keyed on the source,
the compiler, the platform, the flags and whatever else the caller says the build depends on.

`tools/bootstrap.sh` builds them for the machine it runs on (`python -m spsp_policy.prebuild`),
so that no policy node compiles inside its first tick. A cache that is empty or stale at run time
(another CPU, another SPSP_CACHE_DIR) is filled on first use: processes that start at once take
a lock per library, one compiles, the others wait for it and load its file.
"""

from __future__ import annotations

import ctypes
import fcntl
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

NO_COMPILER = "no C compiler"


def cpu_flags() -> str:
    """The CPU's feature flags, /proc/cpuinfo's `flags` (x86) or `Features` (Arm) line: what
    -march=native compiles for, and what a bfloat16 matmul runs on."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                return line
    except OSError:
        pass
    return platform.processor() + platform.machine()


def cache_dir() -> Path:
    default = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "spsp"
    return Path(os.environ.get("SPSP_CACHE_DIR", default))


def _build(compiler: str, flags: Sequence[str], source: Path, target: Path) -> str | None:
    """Compile to `target` atomically; None on success, else the compiler's complaint."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        built = Path(tmp) / target.name
        try:
            done = subprocess.run(
                [compiler, *flags, "-shared", "-fPIC", "-o", str(built), str(source), "-lm"],
                capture_output=True,
                text=True,
            )
        except OSError as error:  # e.g. $CC names no program
            return str(error)[:200]
        if done.returncode != 0:
            return done.stderr.strip()[:200]
        os.replace(built, target)  # concurrent first uses never see half a file
    return None


def _build_once(compiler: str, flags: Sequence[str], source: Path, target: Path) -> str | None:
    """`_build` under an exclusive lock on `target`'s lock file: of processes that find no
    library at once, one compiles and the others wait, then find its file (no six compilers
    on two cores). The lock goes with the process that holds it, whatever ends it."""
    target.parent.mkdir(parents=True, exist_ok=True)
    with open(target.with_suffix(".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if target.exists():  # built by the process that held the lock first
                return None
            return _build(compiler, flags, source, target)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def compile_library(
    source: Path, name: str, flag_sets: Sequence[Sequence[str]], depends_on: str = ""
) -> tuple[ctypes.CDLL | None, str | None]:
    """The library built from `source` with the first flag set that compiles and loads.

    Returns (library, None), or (None, why): NO_COMPILER, or the last complaint.
    """
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        return None, NO_COMPILER
    text = source.read_bytes()
    complaint: str | None = None
    for flags in flag_sets:
        key = text + compiler.encode() + sys.platform.encode() + " ".join(flags).encode()
        tag = hashlib.sha256(key + depends_on.encode()).hexdigest()[:16]
        target = cache_dir() / f"spsp_{name}_{tag}.so"
        if not target.exists():
            complaint = _build_once(compiler, flags, source, target)
            if complaint is not None:
                continue
        try:
            return ctypes.CDLL(str(target)), None
        except OSError as error:  # e.g. built with -fopenmp, but no libgomp at run time
            complaint = str(error)[:200]
    return None, complaint
