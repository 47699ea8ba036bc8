"""Process-wide settings for simulation-heavy processes (training, benchmarks).

Three facts about these CPU machines drive them:
- torch with 2 intra-op threads slowed by up to 36x whenever another process held a core, while
  1 thread barely moved; so simulation runs on one thread unless told otherwise.
- glibc returns every freed block above 128 KiB to the OS (mmap), so each step's fresh
  observation tensors page-fault all over again. Raising the mmap and trim thresholds keeps
  freed memory in the heap for reuse: the batched simulator steps up to ~25% faster at large B.
- bfloat16 matmuls are fast only where the hardware does them: on a Xeon with AMX a PPO update
  under bf16 autocast took about half the float32 time, while on an AMD EPYC with AVX2 alone
  torch emulates them and the same update took 5.5x the float32 time.
"""

from __future__ import annotations

import ctypes
import ctypes.util

import torch

from spsp_sim.native import cpu_flags

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_KEEP_BYTES = 1 << 30


def keep_freed_memory() -> bool:
    """Ask glibc to keep freed blocks for reuse; False where the C library is not glibc."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
        mallopt = libc.mallopt if libc is not None else None
    except (OSError, AttributeError):
        return False
    if mallopt is None:
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, _KEEP_BYTES)) and bool(
        mallopt(_M_TRIM_THRESHOLD, _KEEP_BYTES)
    )


def configure_simulation_process(threads: int = 1) -> None:
    """One call at the start of a training or benchmark process."""
    torch.set_num_threads(threads)
    keep_freed_memory()


# The CPU flags of a native bfloat16 matmul: x86's AMX and AVX512-BF16, Arm's BF16 extension.
_BF16_FLAGS = {"amx_bf16", "avx512_bf16", "bf16"}


def native_bf16(device: torch.device) -> bool:
    """Whether `device` multiplies bfloat16 matrices in hardware (else torch emulates them,
    several times slower than float32)."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return device.type == "cpu" and bool(_BF16_FLAGS & set(cpu_flags().split()))
