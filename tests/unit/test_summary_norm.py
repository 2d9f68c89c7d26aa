"""RunSummary's largest residual norm (``max_R1_norm``): the fast form equals the row-by-row
loop over ``np.linalg.norm`` bit for bit (the summary is part of the golden sidecars)."""

from __future__ import annotations

import warnings

import numpy as np

from spacearm.telemetry.summary import _max_norm


def _loop(R, start):
    out = start
    for r in R:
        out = max(out, float(np.linalg.norm(r)))
    return out


def test_max_norm_equals_the_row_loop_bit_for_bit():
    rng = np.random.default_rng(21)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the overflowing rows, both sides
        for t in range(4000):
            k = int(rng.integers(0, 200))
            R = rng.normal(size=(k, 3)) * 10.0 ** rng.integers(-12, 3, size=(k, 1))
            if k and t % 7 == 1:
                R[rng.integers(0, k)] = np.nan
            if k and t % 11 == 2:
                R[rng.integers(0, k), 1] = np.inf
            if t % 13 == 3:
                R[:] = 0.0
            if k and t % 17 == 4:
                R[:] = np.nan
            if k and t % 19 == 5:
                R[rng.integers(0, k)] = 1e200
            start = (0.0, 1e-9, float(rng.uniform()))[t % 3]
            a, b = _max_norm(R, start), _loop(R, start)
            assert a == b or (np.isnan(a) and np.isnan(b)), (t, a, b)
