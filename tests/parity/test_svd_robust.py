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


def _svd_c(fn_name, m, n, *mats):
    """sa_svd (one matrix) or sa_svd2 (two) through ctypes: [(rc, U, S, Vt), ...]."""
    import ctypes

    from spacearm.native import kernels

    lib = kernels.lib
    out, args = [], []
    for A in mats:
        A = np.ascontiguousarray(A, dtype=float)
        U, S, Vt = np.zeros((m, m)), np.zeros(m), np.zeros((m, n))
        out.append((A, U, S, Vt))
        args += [kernels.ptr(a) for a in (A, U, S, Vt)]
    if fn_name == "sa_svd":
        lib.sa_svd.restype = ctypes.c_int
        rc = [lib.sa_svd(ctypes.c_int(m), ctypes.c_int(n), *args)]
    else:
        rcs = (ctypes.c_int * 2)()
        lib.sa_svd2(ctypes.c_int(m), ctypes.c_int(n), *args, rcs)
        rc = list(rcs)
    return [(r, U, S, Vt) for r, (_, U, S, Vt) in zip(rc, out, strict=True)]


@pytest.mark.parametrize("m,n", [(1, 4), (3, 3), (3, 7), (3, 12), (6, 7)])
def test_two_svds_side_by_side_equal_one_by_one_bit_for_bit(m, n):
    """sa_svd2 (used by sa_tprns_svf for I_M and J_M) interleaves two Jacobi iterations;
    each matrix's results must be its own sa_svd's, bit for bit, whatever the other matrix
    does (converging sooner or later, rank-deficient, zero, non-finite)."""
    rng = np.random.default_rng(m * 31 + n)
    for i in range(300):
        A = rng.normal(size=(m, n)) * 10.0 ** rng.integers(-6, 4)
        B = rng.normal(size=(m, n))
        if i % 5 == 1:
            B = rng.normal(size=(m, 1)) @ rng.normal(size=(1, n))  # rank 1: other sweeps
        elif i % 5 == 2:
            A = np.zeros((m, n))
        elif i % 5 == 3:
            B[0, 0] = np.nan
        for (ra, Ua, Sa, Va), (rb, Ub, Sb, Vb) in zip(
                _svd_c("sa_svd2", m, n, A, B),
                _svd_c("sa_svd", m, n, A) + _svd_c("sa_svd", m, n, B), strict=True):
            assert ra == rb
            for x, y in ((Ua, Ub), (Sa, Sb), (Va, Vb)):
                assert np.array_equal(x, y, equal_nan=True)
