"""The M4 decimation of the run figures (:func:`hitl_bridge.experiments.figures.m4_indices`):
what a line drawn through the kept samples covers is what the whole series covers."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_array_equal

from hitl_bridge.experiments.figures import m4_indices


def _noisy(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.004
    return np.asarray(10.0 * np.sin(0.3 * t) + rng.normal(0.0, 0.5, n), dtype=np.float64)


def test_every_bucket_keeps_its_extremes_and_ends() -> None:
    y = _noisy(75_000)
    buckets = 1000
    i = m4_indices(y, buckets)
    assert np.all(np.diff(i) > 0) and i[0] == 0 and i[-1] == y.size - 1
    assert i.size <= 4 * buckets + 75  # 4 a bucket, and the samples after the last whole one
    k = -(-y.size // buckets)
    kept = np.zeros(y.size, dtype=bool)
    kept[i] = True
    for b in range(0, y.size // k * k, k):  # the line spans the same values in each bucket
        seg = y[b:b + k]
        mine = y[b:b + k][kept[b:b + k]]
        assert mine.min() == seg.min() and mine.max() == seg.max()
        assert kept[b] and kept[b + k - 1]


def test_short_series_are_kept_whole() -> None:
    y = _noisy(3000)
    assert_array_equal(m4_indices(y, 1000), np.arange(3000))


def test_nan_gaps_stay_where_they_are() -> None:
    y = _noisy(20_000)
    y[5003:7777] = np.nan  # a run without a value (e.g. no reference on the ground)
    y[-10:] = np.nan
    i = m4_indices(y, 500)
    for edge in (5002, 5003, 7776, 7777, y.size - 11, y.size - 10):
        assert edge in i
    # every kept finite sample is a sample of y, and the kept NaNs sit in the gaps
    assert np.all(np.isnan(y[i]) == (((i >= 5003) & (i < 7777)) | (i >= y.size - 10)))
