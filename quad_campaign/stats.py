"""Pass rates with Wilson 95 % intervals and error quantiles, per cell of a campaign."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["QUANTILES", "Z95", "cell_summary", "quantiles", "wilson_interval"]

#: two-sided 95 % normal quantile
Z95 = 1.959963984540054
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (Wilson 1927): (low, high).

    Unlike the normal (Wald) interval it stays inside [0, 1] and is not empty at 0 or n
    successes, which is where a robust controller lives.
    """
    if n <= 0:
        return (math.nan, math.nan)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2.0 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / denom
    # at 0 or n successes the bound is exactly 0 or 1 (rounding would leave 1 - 1e-16)
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return (low, high)


def quantiles(values: Iterable[Any]) -> dict[str, float | None]:
    """p5, p25, p50, p75, p95 and max of the finite values (None when there are none)."""
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {**{f"p{round(q * 100)}": None for q in QUANTILES}, "max": None}
    out: dict[str, float | None] = {
        f"p{round(q * 100)}": float(np.quantile(v, q)) for q in QUANTILES
    }
    out["max"] = float(v.max())
    return out


def cell_summary(rows: Sequence[Mapping[str, Any]], criteria: Sequence[str]) -> dict[str, Any]:
    """Summary of one cell's rows: pass rate with its interval, per criterion, quantiles."""
    ran = [r for r in rows if not r.get("error")]
    n = len(ran)
    passes = sum(1 for r in ran if r.get("success") is True)
    low, high = wilson_interval(passes, n)
    per_criterion: dict[str, Any] = {}
    for name in criteria:
        judged = [r for r in ran if r.get(name) is not None]
        held = sum(1 for r in judged if r.get(name) is True)
        lo, hi = wilson_interval(held, len(judged))
        per_criterion[name] = {
            "n": len(judged),
            "held": held,
            "rate": held / len(judged) if judged else None,
            "wilson95": [lo, hi] if judged else None,
        }
    return {
        "runs": len(rows),
        "errors": len(rows) - n,
        "n": n,
        "passes": passes,
        "pass_rate": passes / n if n else None,
        "wilson95": [low, high] if n else None,
        "criteria": per_criterion,
        "collisions": sum(1 for r in ran if r.get("collision") is True),
        "failsafes": sum(1 for r in ran if r.get("failsafe") is True),
        "terminal_error_m": quantiles(r.get("terminal_error_m") for r in ran),
        "max_tracking_error_m": quantiles(r.get("max_tracking_error_m") for r in ran),
        "rms_tracking_error_m": quantiles(r.get("rms_tracking_error_m") for r in ran),
        "min_clearance_m": quantiles(r.get("min_clearance_m") for r in ran),
    }
