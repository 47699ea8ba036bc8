"""Optimal sheep-to-food matching for a whole batch: mean and max of the matched distances.

The batch is solved by a small C routine (`_assignment.c`), compiled with the system C compiler
on first use and cached under $SPSP_CACHE_DIR (default ~/.cache/spsp). One call per batch
instead of one scipy call per environment is what makes the food task's reward cheap. Without a
C compiler it falls back, with a warning, to scipy's solver in a loop: same results, slower.
"""

from __future__ import annotations

import ctypes
import warnings
from functools import cache
from pathlib import Path

import numpy as np

from spsp_sim.native import NO_COMPILER, compile_library

_SOURCE = Path(__file__).with_name("_assignment.c")


@cache
def library() -> ctypes.CDLL | None:
    """The compiled solver, building it if needed; None when no C compiler works."""
    lib, complaint = compile_library(_SOURCE, "assignment", [["-O2"]])
    if lib is None:
        if complaint == NO_COMPILER:
            warnings.warn(
                "no C compiler: food rewards use scipy per environment (slower)", stacklevel=3
            )
        else:
            warnings.warn(
                f"could not compile {_SOURCE.name} ({complaint}); "
                "food rewards use scipy per environment (slower)",
                stacklevel=3,
            )
        return None
    lib.spsp_batched_assignment.restype = ctypes.c_int
    lib.spsp_batched_assignment.argtypes = (
        [ctypes.c_void_p] * 3 + [ctypes.c_int64] * 3 + [ctypes.c_void_p] * 4
    )
    return lib


def _scipy_loop(
    cost: np.ndarray, rows: np.ndarray, cols: np.ndarray, rows_out: np.ndarray | None
) -> tuple[np.ndarray, ...]:
    # imported here: scipy.optimize costs every process that imports the tasks ~0.5 s of start-up
    # (each robot's policy node, the sim, the bridge), and only this fallback uses it
    from scipy.optimize import linear_sum_assignment

    mean, worst = np.zeros(len(cost)), np.zeros(len(cost))
    for b in range(len(cost)):
        c = cost[b][np.ix_(rows[b], cols[b])]
        if rows_out is not None:
            rows_out[b] = 0.0
        if c.size:
            r, k = linear_sum_assignment(c)
            mean[b], worst[b] = c[r, k].mean(), c[r, k].max()
            if rows_out is not None:
                present = np.flatnonzero(rows[b])
                rows_out[b, present] = mean[b]  # left unmatched: the mean
                rows_out[b, present[r]] = c[r, k]
    return mean, worst


def batched_assignment(
    cost: np.ndarray,
    row_ok: np.ndarray,
    col_ok: np.ndarray,
    row_potential: np.ndarray | None = None,
    use_c: bool = True,
    rows_out: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Mean [B] and max [B] matched cost of the optimal assignment of each [R, C] problem.

    Only rows/columns marked in row_ok [B, R] / col_ok [B, C] take part; the smaller side is
    matched completely. Problems with nothing to match give 0. `row_potential` [B, R] float64,
    when given, warm-starts the solver from the previous call's duals and is updated in place;
    it changes the speed, never the result. `rows_out` [B, R] float64, when given, receives
    each row's own matched cost (a present row left unmatched gets the mean, an absent one 0).
    """
    cost = np.ascontiguousarray(cost, dtype=np.float64)
    row_ok = np.ascontiguousarray(row_ok, dtype=np.bool_)
    col_ok = np.ascontiguousarray(col_ok, dtype=np.bool_)
    batch, rows, cols = cost.shape
    lib = library() if use_c else None
    if rows_out is not None and (
        rows_out.shape != (batch, rows)
        or rows_out.dtype != np.float64
        or not rows_out.flags.c_contiguous
    ):
        raise ValueError(f"rows_out must be C-contiguous float64 of shape {(batch, rows)}")
    if lib is None:
        return _scipy_loop(cost, row_ok, col_ok, rows_out)
    if row_potential is None:
        row_potential = np.zeros((batch, rows))
    if row_potential.shape != (batch, rows) or row_potential.dtype != np.float64:
        raise ValueError(f"row_potential must be float64 of shape {(batch, rows)}")
    if not row_potential.flags.c_contiguous:
        raise ValueError("row_potential must be C-contiguous (it is updated in place)")
    mean, worst = np.empty(batch), np.empty(batch)
    status = lib.spsp_batched_assignment(
        cost.ctypes.data,
        row_ok.ctypes.data,
        col_ok.ctypes.data,
        batch,
        rows,
        cols,
        row_potential.ctypes.data,
        mean.ctypes.data,
        worst.ctypes.data,
        None if rows_out is None else rows_out.ctypes.data,
    )
    if status != 0:
        raise MemoryError("batched assignment: out of memory")
    return mean, worst
