"""The M4 decimation of the run figures (:func:`hitl_bridge.experiments.figures.m4_indices`):
what a line drawn through the kept samples spans is what the whole series spans."""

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


def _ink_extent(tt: np.ndarray, yy: np.ndarray, ylim: tuple[float, float]
                ) -> tuple[np.ndarray, np.ndarray]:
    """The topmost and bottommost inked row of every pixel column of ``yy`` drawn as the run
    figures draw a line (0.8 pt, antialiased) on an 880 x 330 px canvas with no frame."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3))
    ax.set_axis_off()
    fig.subplots_adjust(0, 0, 1, 1)
    ax.plot(tt, yy, lw=0.8)
    ax.set_xlim(tt[0], tt[-1])
    ax.set_ylim(*ylim)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    buf.seek(0)
    ink = plt.imread(buf)[..., :3].min(axis=2) < 0.95
    assert ink.shape == (330, 880) and ink.any(axis=0).all()
    return ink.argmax(axis=0), ink.shape[0] - 1 - ink[::-1].argmax(axis=0)


def test_the_drawn_line_spans_what_the_whole_series_spans() -> None:
    """A 300 s random walk at 250 Hz (75,000 samples, every column crossed many times), drawn
    whole and through M4 at two buckets per pixel column (what the figures do): in every
    pixel column the ink reaches the same top and bottom rows within 8 px of 330, and within
    2 px in 90 % of the columns (measured: 46 % equal, 92.5 % within 2, at most 7; the buckets'
    edges do not fall on the columns' edges, and antialiasing shades the faint ends)."""
    from hitl_bridge.experiments.figures import series

    rng = np.random.default_rng(0)
    t = np.arange(75_000, dtype=np.float64) * 0.004
    y = np.asarray(np.cumsum(rng.standard_normal(t.size)) * 0.05 + 3.0 * np.sin(t), np.float64)
    ylim = (float(y.min()) - 1.0, float(y.max()) + 1.0)
    top, bottom = _ink_extent(t, y, ylim)
    tt, yy = series(t, y, 880)
    assert tt.size < 8000  # about 4 per bucket
    top_m4, bottom_m4 = _ink_extent(tt, yy, ylim)
    err = np.maximum(np.abs(top - top_m4), np.abs(bottom - bottom_m4))
    assert err.max() <= 8
    assert np.mean(err <= 2) >= 0.90
