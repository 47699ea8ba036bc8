"""How an evaluation's result shows in a table cell: its mean, a difference, mean ± 95% ci.

A result is `spsp_policy.evaluate`'s record, or None where the policy is not trained.
"""

from __future__ import annotations

from typing import Any


def mean(result: dict[str, Any] | None, key: str) -> float | None:
    """The mean of metric `key`; None for no result."""
    return None if result is None else result["metrics"][key]["mean"]


def number(value: float | None, digits: int, signed: bool = False) -> str:
    """`value` at `digits` decimals ("n/a" for None), never "-0.00"; with a sign if `signed`."""
    if value is None:
        return "n/a"
    value = round(value, digits) + 0.0  # no "-0.00"
    return f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"


def gap(result: dict[str, Any], base: dict[str, Any], key: str) -> float | None:
    """result - base in metric `key`; None where either has no mean."""
    a, b = mean(result, key), mean(base, key)
    return None if a is None or b is None else a - b


def with_ci(result: dict[str, Any] | None, key: str, digits: int) -> str:
    """'mean ± ci95' of metric `key` ('n/a' without a mean, the mean alone without an
    interval)."""
    metric = None if result is None else result["metrics"][key]
    if metric is None or metric["mean"] is None:
        return "n/a"
    ci = f" ± {metric['ci95']:.{digits}f}" if metric["ci95"] is not None else ""
    return f"{metric['mean']:.{digits}f}{ci}"
