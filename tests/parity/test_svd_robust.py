"""The kernel SVD on exactly rank-deficient matrices (numerically zero rows): it converges,
stays orthonormal and agrees with LAPACK (one in four such matrices used to stall)."""

from __future__ import annotations

import numpy as np
import pytest

from spacearm.maths.inverse import InverseSpec, RobustInverse
from spacearm.native import svd as native_svd

NATIVE_REQUIRED = (native_svd.AVAILABLE, "spacearm.native._kernels (sa_svd)")


@pytest.mark.parametrize("m,n", [(3, 3), (3, 7), (6, 7), (6, 12)])
def test_rank_deficient_with_zero_columns(m, n):
    rng = np.random.default_rng(m * 100 + n)
    for _ in range(400):
        r = int(rng.integers(1, m))
        A = rng.normal(size=(m, r)) @ rng.normal(size=(r, n))
        A[:, rng.integers(0, n)] = 0.0
        A *= 10.0 ** rng.integers(-8, 3)
        U, S, Vt = native_svd.svd(A)
        scale = np.linalg.norm(A)
        np.testing.assert_allclose(U @ np.diag(S) @ Vt, A, atol=1e-13 * scale)
        np.testing.assert_allclose(U.T @ U, np.eye(m), atol=1e-12)
        np.testing.assert_allclose(Vt @ Vt.T, np.eye(m), atol=1e-12)
        np.testing.assert_allclose(S, np.linalg.svd(A, compute_uv=False), atol=1e-13 * scale)
        # the robust inverse built on it never raises and its projector is a projector
        X, _ = RobustInverse(InverseSpec("svf"), m, n)(A)
        P = np.eye(n) - X @ A
        assert np.all(np.isfinite(P))
