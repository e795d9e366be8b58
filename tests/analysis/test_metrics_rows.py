"""quad_analysis.metrics on whole arrays gives the bits of its row-by-row definitions
(the LQR's forward model a row at a time, one hold after another, ``np.median``)."""

from __future__ import annotations

import math

import numpy as np

from quad_analysis import metrics
from tests.analysis.by_rows import assert_identical, assert_metrics_by_rows


def test_the_metrics_on_whole_arrays_are_the_row_by_row_ones() -> None:
    rng = np.random.default_rng(7)
    n = 301
    stamp = np.cumsum(rng.uniform(0.05, 0.15, n))
    command = rng.uniform(300.0, 900.0, (n, 4))
    states = rng.normal(0.0, 0.4, (n, 12))
    states[[3, 70], 7] = math.nan  # no attitude there: only u1
    assert_metrics_by_rows(stamp, command, states)
    for values in (np.array([3.0, 1.0, 2.0, 5.0]), np.array([2.0, math.nan, 1.0]), gaps_of(stamp)):
        assert_identical(metrics.median(values), float(np.median(values)))


def gaps_of(stamp: np.ndarray) -> np.ndarray:
    return np.diff(stamp)[:-1]  # an even count
