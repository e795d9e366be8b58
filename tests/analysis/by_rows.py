"""What the analysis computed before it took whole arrays, and a comparison of every field,
for the tests that check the faster code gives the same bits (test_metrics_rows,
test_bulk_read)."""

from __future__ import annotations

import dataclasses
import math
import struct
from typing import Any

import numpy as np

from quad_analysis import metrics
from quad_msgs_py.vehicle import input_from_squared_speeds, load_vehicle


def assert_identical(a: Any, b: Any, path: str = "") -> None:
    """The same value: arrays of the same dtype, shape and bytes; floats of the same bits
    (NaN included, the sign of zero too); dataclasses, sequences and mappings field by field."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        assert (a.dtype, a.shape) == (b.dtype, b.shape), path
        assert a.tobytes() == b.tobytes(), path
    elif dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            assert_identical(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, list | tuple):
        assert type(a) is type(b) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_identical(x, y, f"{path}[{i}]")
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for key in a:
            assert_identical(a[key], b[key], f"{path}[{key!r}]")
    elif isinstance(a, float):
        assert type(b) is float, path
        assert struct.pack("<d", a) == struct.pack("<d", b), (path, a, b)
    else:
        assert a == b, (path, a, b)


def hold_mean_squared_speeds_by_rows(
    stamp_s: np.ndarray, command: np.ndarray, time_constant_s: float
) -> np.ndarray:
    """The hold means as quad_analysis.metrics computed them before, one hold at a time."""
    c = np.asarray(command, dtype=float).reshape(-1, 4)
    dt = metrics.hold_intervals_s(stamp_s)
    out = np.empty_like(c)
    w0 = c[0].copy()
    for k in range(c.shape[0]):
        h = max(float(dt[k]), 1e-12)
        r = h / time_constant_s
        b1 = (1.0 - math.exp(-r)) / r
        b2 = (1.0 - math.exp(-2.0 * r)) / (2.0 * r)
        d = w0 - c[k]
        out[k] = c[k] ** 2 + 2.0 * c[k] * d * b1 + d**2 * b2
        w0 = c[k] + d * math.exp(-r)
    return out


def assert_metrics_by_rows(stamp_s: np.ndarray, command: np.ndarray, states: np.ndarray) -> None:
    """The inputs, hold means and last hold of quad_analysis.metrics: those of the rows."""
    vehicle = load_vehicle()
    w2 = command**2
    by_rows = np.full((w2.shape[0], 4), np.nan)
    by_rows[:, 0] = (np.asarray(vehicle.mixer, dtype=float)[0] @ w2.T) / vehicle.mass_kg
    for k in range(w2.shape[0]):
        if np.all(np.isfinite(states[k, 6:12])):
            by_rows[k] = input_from_squared_speeds(vehicle, w2[k], states[k, 6:9], states[k, 9:12])
    assert_identical(metrics.inputs_from_squared_speeds(vehicle, w2, states), by_rows)
    tau = vehicle.motor_time_constant_s
    assert_identical(
        metrics.hold_mean_squared_speeds(stamp_s, command, tau),
        hold_mean_squared_speeds_by_rows(stamp_s, command, tau),
    )
    gaps = np.diff(stamp_s)
    assert_identical(metrics.median(gaps), float(np.median(gaps)))
