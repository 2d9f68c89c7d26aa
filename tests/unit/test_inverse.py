"""Robust inverses (spacearm.maths.inverse) and the small-SVD C kernel (spacearm.native.svd,
native/svd.c)."""

import ctypes

import numpy as np
import pytest
from helpers.native import require

from spacearm.maths import inverse as inv
from spacearm.native import svd as native_svd


@pytest.fixture
def kernel():
    """The C kernel's tests: they fail with SPACEARM_NATIVE=on and no build (helpers.native)."""
    require(native_svd.AVAILABLE, "spacearm.native._kernels (sa_svd)")


needs_kernel = pytest.mark.usefixtures("kernel")

SIZES = [(m, n) for m in (1, 2, 3, 6) for n in range(max(m, 3), 13)] + [(8, 8), (8, 32), (3, 32)]


@pytest.fixture(params=["native", "numpy"])
def backend(request, monkeypatch):
    if request.param == "native" and not native_svd.AVAILABLE:
        require(False, "spacearm.native._kernels (sa_svd)")
    if request.param == "numpy":
        monkeypatch.setattr(native_svd, "AVAILABLE", False)
    return request.param


def with_singular_values(rng, s, n):
    """m x n matrix with prescribed singular values s (length m)."""
    m = len(s)
    U = np.linalg.qr(rng.standard_normal((m, m)))[0]
    V = np.linalg.qr(rng.standard_normal((n, m)))[0]
    return (U * s) @ V.T


def rank_deficient(rng, m, n, r):
    return rng.standard_normal((m, r)) @ rng.standard_normal((r, n))


def check_svd(A, U, S, Vt, atol=1e-13):
    m, n = A.shape
    scale = max(1.0, np.abs(A).max())
    assert U.shape == (m, m) and S.shape == (m,) and Vt.shape == (m, n)
    assert np.all(S >= 0) and np.all(np.diff(S) <= 0)
    np.testing.assert_allclose(U.T @ U, np.eye(m), atol=atol)
    np.testing.assert_allclose(Vt @ Vt.T, np.eye(m), atol=atol)
    np.testing.assert_allclose((U * S) @ Vt, A, atol=atol * scale)
    np.testing.assert_allclose(S, np.linalg.svd(A, compute_uv=False), atol=atol * scale)


# --------------------------------------------------------------------------- SVD kernel


@needs_kernel
@pytest.mark.parametrize("m,n", SIZES)
def test_kernel_svd_random(m, n):
    rng = np.random.default_rng(100 * m + n)
    for _ in range(5):
        A = rng.standard_normal((m, n))
        ws = native_svd.SvdWorkspace(m, n)
        U, S, Vt = ws(A)
        assert 1 <= ws.sweeps <= 60
        check_svd(A, U, S, Vt)
        # singular vectors agree with numpy up to sign (distinct singular values)
        Un, _, Vtn = np.linalg.svd(A, full_matrices=False)
        np.testing.assert_allclose(np.abs(np.sum(U * Un, axis=0)), 1.0, atol=1e-9)
        np.testing.assert_allclose(np.abs(np.sum(Vt * Vtn, axis=1)), 1.0, atol=1e-9)


@needs_kernel
@pytest.mark.parametrize("m,n", [(2, 5), (3, 7), (3, 12), (6, 7), (6, 12)])
def test_kernel_svd_rank_deficient_and_tiny(m, n):
    rng = np.random.default_rng(7 * m + n)
    for r in range(m):
        check_svd(*(lambda A: (A, *native_svd.svd(A)))(rank_deficient(rng, m, n, r)))
    s = np.geomspace(1.0, 0.1, m)
    s[-1] = 1e-10
    A = with_singular_values(rng, s, n)
    U, S, Vt = native_svd.svd(A)
    check_svd(A, U, S, Vt)
    assert S[-1] == pytest.approx(1e-10, rel=1e-4)


@needs_kernel
@pytest.mark.parametrize("m,n", [(1, 1), (3, 3), (3, 7), (6, 12), (8, 32)])
def test_kernel_svd_zero_and_exact_duplicates(m, n):
    U, S, Vt = native_svd.svd(np.zeros((m, n)))
    assert np.all(S == 0.0)
    np.testing.assert_allclose(U.T @ U, np.eye(m), atol=1e-15)
    np.testing.assert_allclose(Vt @ Vt.T, np.eye(m), atol=1e-15)
    if m >= 2:  # two identical rows: an exactly zero singular value
        A = np.random.default_rng(3).standard_normal((m, n))
        A[1] = A[0]
        check_svd(A, *native_svd.svd(A))


@needs_kernel
def test_kernel_svd_graded_relative_accuracy():
    """One-sided Jacobi keeps relative accuracy on row-graded matrices D Q."""
    rng = np.random.default_rng(5)
    Q = np.linalg.qr(rng.standard_normal((7, 3)))[0].T
    d = np.array([1.0, 1e-6, 1e-12])
    S = native_svd.svd(d[:, None] * Q)[1]
    np.testing.assert_allclose(S, d, rtol=1e-12)


@needs_kernel
@pytest.mark.parametrize("scale", [1e-305, 1e-200, 1e-100, 1e100, 1e200, 1e300])
def test_kernel_svd_scale_invariant(scale):
    """Exact power-of-two prescaling: no overflow / underflow of squared norms."""
    B = np.random.default_rng(6).standard_normal((3, 7))
    U, S, Vt = native_svd.svd(scale * B)
    np.testing.assert_allclose(S / scale, np.linalg.svd(B, compute_uv=False), rtol=1e-13)
    np.testing.assert_allclose((U * (S / scale)) @ Vt, B, atol=1e-13)


@needs_kernel
def test_kernel_rejects_nonfinite_and_sizes():
    A = np.ones((3, 7))
    A[1, 2] = np.nan
    with pytest.raises(np.linalg.LinAlgError):
        native_svd.SvdWorkspace(3, 7)(A)
    with pytest.raises(np.linalg.LinAlgError):
        inv.svf(A)
    with pytest.raises(ValueError):
        native_svd.SvdWorkspace(9, 10)
    with pytest.raises(ValueError):
        native_svd.SvdWorkspace(3, 2)
    with pytest.raises(ValueError):
        native_svd.SvdWorkspace(3, 7)(np.ones(7))  # no silent broadcasting


@needs_kernel
def test_kernel_filtered_pinv_and_pinv_svf():
    rng = np.random.default_rng(11)
    A = rng.standard_normal((3, 7))
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    gain = np.array([0.3, -1.0, 2.5])
    X = np.zeros((7, 3))
    ptr = [ctypes.c_void_p(a.ctypes.data) for a in (U, S, Vt, gain, X)]
    native_svd._lib.sa_filtered_pinv(3, 7, *ptr)
    np.testing.assert_allclose(X, Vt.T @ np.diag(gain) @ U.T, atol=1e-14)
    s0, nu = 1e-2, 15.0
    Xs, Ss = np.zeros((7, 3)), np.zeros(3)
    Ac = np.ascontiguousarray(A)
    rc = native_svd._lib.sa_pinv_svf(3, 7, Ac.ctypes.data, s0, nu, Xs.ctypes.data, Ss.ctypes.data)
    assert rc >= 1
    np.testing.assert_allclose(Ss, S, atol=1e-14)
    np.testing.assert_allclose(Xs, Vt.T @ np.diag(1 / inv.svf_filter(S, s0, nu)) @ U.T, atol=1e-13)


def test_thin_svd(backend):
    rng = np.random.default_rng(2)
    for shape in [(3, 7), (7, 3), (6, 12), (40, 3)]:
        A = rng.standard_normal(shape)
        U, S, Vt = inv.thin_svd(A)
        np.testing.assert_allclose((U * S) @ Vt, A, atol=1e-13)
        np.testing.assert_allclose(S, np.linalg.svd(A, compute_uv=False), atol=1e-13)


# --------------------------------------------------------------------------- pinv


@pytest.mark.parametrize("shape,rank", [((3, 7), 3), ((3, 7), 2), ((6, 7), 4), ((7, 3), 3)])
def test_pinv_penrose(backend, shape, rank):
    rng = np.random.default_rng(sum(shape) + rank)
    A = rank_deficient(rng, *shape, rank)
    X, info = inv.pinv(A)
    tol = 1e-11
    np.testing.assert_allclose(A @ X @ A, A, atol=tol)
    np.testing.assert_allclose(X @ A @ X, X, atol=tol)
    np.testing.assert_allclose((A @ X).T, A @ X, atol=tol)
    np.testing.assert_allclose((X @ A).T, X @ A, atol=tol)
    np.testing.assert_allclose(X, np.linalg.pinv(A, rcond=1e-12), atol=1e-10)
    assert info.kind == "pinv" and info.damping == 0.0
    assert info.engaged == (rank < min(shape))
    if rank < min(shape):
        assert info.condition_number > 1e12


def test_pinv_zero_matrix(backend):
    X, info = inv.pinv(np.zeros((3, 7)))
    assert np.all(X == 0) and X.shape == (7, 3)
    assert info.condition_number == np.inf and info.engaged


# --------------------------------------------------------------------------- SVF


def test_svf_filter_limits():
    s0, nu = 5e-7, 15.0
    assert inv.svf_filter(0.0, s0, nu) == pytest.approx(s0, rel=1e-15)
    s = np.geomspace(1e-14, 1e4, 2000)
    f = inv.svf_filter(s, s0, nu)
    assert np.all(f >= s) and np.all(f[s < 1.0] > s[s < 1.0])  # f(s) > s (up to rounding)
    assert np.all(f >= s0)
    assert np.all(np.diff(f) > 0)  # monotone
    # 1/f -> 1/s0 as s -> 0, f ~ s for large s
    assert 1 / inv.svf_filter(1e-14, s0, nu) == pytest.approx(1 / s0, rel=1e-7)
    np.testing.assert_allclose(f[s > 1.0] / s[s > 1.0], 1.0, rtol=1e-7)
    # the printed rational form of eq. 33 equals the rewritten one (notes E13)
    g = (s**3 + nu * s**2 + 2 * s + 2 * s0) / (s**2 + nu * s + 2)
    np.testing.assert_allclose(f, g, rtol=1e-12)
    # larger s0 (still s0 nu < 2): same properties
    f2 = inv.svf_filter(s, 0.1, nu)
    assert np.all(np.diff(f2) > 0) and np.all(f2 >= 0.1) and np.all(f2[s < 1.0] > s[s < 1.0])


@pytest.mark.parametrize("smin", [1.0, 1e-3, 1e-7, 1e-10])
def test_svf_matches_reference(backend, smin):
    rng = np.random.default_rng(17)
    s0, nu = 1e-3, 15.0
    A = with_singular_values(rng, np.array([2.0, 0.7, smin]), 7)
    X, info, Ahat = inv.svf(A, s0, nu, return_filtered=True)
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    f = inv.svf_filter(S, s0, nu)
    # For s_min << s0 the SVF inverse is ill-conditioned in A: a backward-stable SVD moves
    # v_l by ~eps ||A|| / s_min (into the null space of A), and X by that / s0.
    rtol = 1e-9 + 1e-14 / smin
    np.testing.assert_allclose(X, Vt.T @ np.diag(1 / f) @ U.T, atol=rtol / s0, rtol=rtol)
    np.testing.assert_allclose(Ahat, (U * f) @ Vt, atol=1e-13)
    np.testing.assert_allclose(np.linalg.pinv(Ahat), X, atol=1e-8 / s0)  # X = A_hat^#
    # eq. 35 (notes E13): cond(A_hat) = f(s_1)/f(s_l), bounded by f(s_1)/s0
    assert np.linalg.cond(Ahat) == pytest.approx(f[0] / f[-1], rel=1e-6)
    assert np.linalg.cond(Ahat) <= f[0] / s0 * (1 + 1e-12)
    assert np.linalg.norm(X, 2) <= 1 / s0 * (1 + 1e-12)
    assert info.kind == "svf" and info.damping == 0.0
    assert info.engaged == (smin <= 1e-3)  # f(s)/s - 1 = 2 s0 / (s^2 + nu s + 2) s > 1e-3
    assert info.condition_number == pytest.approx(2.0 / min(0.7, smin), rel=1e-5)


def test_svf_bounded_at_singularity(backend):
    s0 = 5e-7
    rng = np.random.default_rng(4)
    for t in np.geomspace(1e-3, 1e-16, 14):
        A = with_singular_values(rng, np.array([1.0, 0.5, t]), 7)
        X, info = inv.svf(A, s0, 15.0)
        assert np.linalg.norm(X, 2) <= 1 / s0 * (1 + 1e-9)
        assert info.engaged == (2 * s0 / ((t * t + 15 * t + 2) * t) > 1e-3)
    X, info = inv.svf(np.zeros((3, 7)), s0, 15.0)
    np.testing.assert_allclose(np.linalg.svd(X, compute_uv=False), 1 / s0, rtol=1e-12)


def test_svf_projector_is_not_a_projector(backend):
    """notes E16: I - A_hat^# A is not idempotent near a singularity; it is for s >> s0."""
    rng = np.random.default_rng(8)
    s0 = 1e-3
    A = with_singular_values(rng, np.array([1.0, 0.5, 1e-3]), 7)
    X, _ = inv.svf(A, s0, 15.0)
    P = np.eye(7) - X @ A
    assert np.linalg.norm(P @ P - P) > 0.1
    A = with_singular_values(rng, np.array([1.0, 0.5, 0.3]), 7)
    X, _ = inv.svf(A, 5e-7, 15.0)
    P = np.eye(7) - X @ A
    assert np.linalg.norm(P @ P - P) < 1e-5


# --------------------------------------------------------------------------- DLS


@pytest.mark.parametrize("shape", [(3, 7), (6, 7), (7, 3), (3, 3)])
@pytest.mark.parametrize("lam", [0.0, 1e-3, 0.1, 2.0])
def test_dls_normal_equations(backend, shape, lam):
    rng = np.random.default_rng(shape[0] * 10 + shape[1])
    A = rng.standard_normal(shape)
    X, info = inv.dls(A, lam)
    ref = np.linalg.solve(A.T @ A + lam**2 * np.eye(shape[1]), A.T) if lam > 0 else None
    if ref is None:
        ref = np.linalg.pinv(A)
    np.testing.assert_allclose(X, ref, atol=1e-8)  # ref: cond(A^T A + l^2 I) up to 1e7
    ref2 = A.T @ np.linalg.inv(A @ A.T + lam**2 * np.eye(shape[0])) if lam > 0 else ref
    if lam > 0 or shape[0] <= shape[1]:
        np.testing.assert_allclose(X, ref2, atol=1e-8)
    assert info.damping == pytest.approx(lam) and info.kind == "dls"


def test_dls_bounded_at_singularity(backend):
    rng = np.random.default_rng(9)
    lam = 0.05
    worst = 0.0
    for t in [*np.geomspace(1.0, 1e-12, 30), lam, 0.0]:
        A = with_singular_values(rng, np.array([1.0, 0.5, t]), 7)
        X, info = inv.dls(A, lam)
        nx = np.linalg.norm(X, 2)
        assert nx <= 1 / (2 * lam) * (1 + 1e-12)
        worst = max(worst, nx)
        assert info.engaged == (lam**2 > 1e-3 * t**2)
    assert worst == pytest.approx(1 / (2 * lam), rel=1e-9)  # attained at s = lambda


def test_dls_variable_switch_and_continuity(backend):
    rng = np.random.default_rng(10)
    lmax, eps = 0.1, 0.05
    V = np.linalg.qr(rng.standard_normal((7, 3)))[0]
    Uo = np.linalg.qr(rng.standard_normal((3, 3)))[0]

    def A_of(t):
        return (Uo * np.array([1.0, 0.5, t])) @ V.T

    # above epsilon: exactly the pseudoinverse, not engaged
    for t in [eps, 0.06, 0.3]:
        X, info = inv.dls_variable(A_of(t), lmax, eps)
        assert not info.engaged and info.damping == 0.0
        np.testing.assert_allclose(X, np.linalg.pinv(A_of(t)), atol=1e-12)
    # below: damping from the formula, bounded output
    for t in [0.049, 0.02, 1e-6, 0.0]:
        X, info = inv.dls_variable(A_of(t), lmax, eps)
        lam = np.sqrt(1 - (t / eps) ** 2) * lmax
        assert info.engaged and info.damping == pytest.approx(lam, rel=1e-9, abs=1e-12)
        ref = np.linalg.solve(A_of(t).T @ A_of(t) + lam**2 * np.eye(7), A_of(t).T)
        np.testing.assert_allclose(X, ref, atol=1e-9)
        assert np.linalg.norm(X, 2) <= 1 / (2 * lam) * (1 + 1e-12)
    # continuity across s_min = epsilon
    ts = np.linspace(eps * 0.9, eps * 1.1, 401)
    Xs = np.array([inv.dls_variable(A_of(t), lmax, eps)[0] for t in ts])
    # |dX/ds_min| <= ~3e3 here, so steps of 2.5e-5 move X by < 0.1; switching lambda on
    # abruptly (0 -> lambda_max) would jump the gain from 20 to 4.
    assert np.abs(np.diff(Xs, axis=0)).max() < 0.2


# --------------------------------------------------------------------------- fast == numpy


@needs_kernel
@pytest.mark.parametrize(
    "method,params",
    [
        ("pinv", {"rcond": 1e-12}),
        ("svf", {"sigma0": 5e-7, "nu": 15.0}),
        ("svf", {"sigma0": 0.05, "nu": 3.0}),
        ("dls", {"damping": 0.05}),
        ("dls_variable", {"lambda_max": 0.1, "epsilon": 0.3}),
    ],
)
def test_fast_equals_numpy(monkeypatch, method, params):
    rng = np.random.default_rng(12)
    mats = [rng.standard_normal(shape) for shape in [(3, 7), (6, 7), (3, 12), (7, 3), (8, 32)]]
    mats += [with_singular_values(rng, np.array([1.0, 0.3, s]), 7) for s in (1e-2, 1e-6, 1e-10)]
    mats += [rank_deficient(rng, 3, 7, 2)] if method != "svf" else []
    mats += [np.zeros((3, 7))] if method != "svf" else []
    for A in mats:
        Xf, inf_f = inv.robust_inverse(A, method, **params)
        with monkeypatch.context() as mp:
            mp.setattr(native_svd, "AVAILABLE", False)
            Xn, inf_n = inv.robust_inverse(A, method, **params)
        # both SVDs are backward stable: agreement to ~eps cond(A) (inherent, see above)
        scale = max(1.0, np.abs(Xn).max())
        cond = min(inf_n.condition_number, 1e12)
        np.testing.assert_allclose(Xf, Xn, atol=(1e-10 + 1e-14 * cond) * scale)
        np.testing.assert_allclose(inf_f.singular_values, inf_n.singular_values, atol=1e-13)
        assert inf_f.engaged == inf_n.engaged and inf_f.kind == inf_n.kind == method
        assert inf_f.damping == pytest.approx(inf_n.damping, rel=1e-9, abs=1e-15)
        if np.isfinite(inf_n.condition_number) and inf_n.condition_number < 1e8:
            assert inf_f.condition_number == pytest.approx(inf_n.condition_number, rel=1e-8)


@needs_kernel
def test_fast_equals_numpy_svf_rank_deficient(monkeypatch):
    """Exact rank loss: the null direction is arbitrary, but X A and X restricted to the range
    of A agree (see the module docstring)."""
    rng = np.random.default_rng(13)
    A = rank_deficient(rng, 3, 7, 2)
    Xf, _, Af = inv.svf(A, 1e-3, 15.0, return_filtered=True)
    with monkeypatch.context() as mp:
        mp.setattr(native_svd, "AVAILABLE", False)
        Xn, _, An = inv.svf(A, 1e-3, 15.0, return_filtered=True)
    np.testing.assert_allclose(Xf @ A, Xn @ A, atol=1e-10)
    Ur = np.linalg.svd(A)[0][:, :2]
    np.testing.assert_allclose(Xf @ Ur, Xn @ Ur, atol=1e-10)
    np.testing.assert_allclose(Af.T @ Ur, An.T @ Ur, atol=1e-12)


# --------------------------------------------------------------------------- RobustInverse


@pytest.mark.parametrize("method", inv.METHODS)
@pytest.mark.parametrize("shape", [(3, 7), (6, 12), (7, 3), (9, 40)])
def test_robust_inverse_object(backend, method, shape):
    spec = inv.InverseSpec(method, sigma0=1e-3, damping=0.05, lambda_max=0.1, epsilon=0.5)
    ri = inv.RobustInverse(spec, *shape, filtered=method == "svf")
    assert ri.uses_native == (backend == "native" and native_svd.fits(*sorted(shape)))
    rng = np.random.default_rng(14)
    for k in range(3):
        A = rng.standard_normal(shape)
        if k == 2:  # near-singular
            s = np.geomspace(1.0, 1e-4, min(shape))
            A = with_singular_values(rng, s, max(shape))
            A = A.T if shape[0] > shape[1] else A
        X, engaged = ri(A)
        Xr, info = inv.robust_inverse(A, spec)
        np.testing.assert_allclose(X, Xr, atol=1e-9 * max(1.0, np.abs(Xr).max()))
        assert engaged == info.engaged and isinstance(engaged, bool)
        full = ri.info()
        np.testing.assert_allclose(full.singular_values, info.singular_values, atol=1e-13)
        assert full.damping == pytest.approx(info.damping, abs=1e-15)
        assert full.kind == method
        assert ri.condition_number == pytest.approx(info.condition_number, rel=1e-8)
        if method == "svf":
            Ahat = inv.svf(A, 1e-3, 15.0, return_filtered=True)[2]
            np.testing.assert_allclose(ri.filtered, Ahat, atol=1e-12)
    assert ri(A)[0] is ri(A)[0]  # reused buffer
    with pytest.raises(ValueError):
        ri(np.ones((shape[0] + 1, shape[1])))


# --------------------------------------------------------------------------- parameters


@pytest.mark.parametrize(
    "kwargs",
    [
        {"method": "svd"},
        {"method": "svf", "sigma0": 0.0},
        {"method": "svf", "sigma0": -1e-3},
        {"method": "svf", "nu": float("nan")},
        {"method": "dls", "damping": -0.1},
        {"method": "dls", "damping": float("inf")},
        {"method": "dls_variable", "lambda_max": -1.0},
        {"method": "dls_variable", "epsilon": float("nan")},
        {"method": "pinv", "rcond": -1e-12},
        {"method": "pinv", "rcond": "x"},
    ],
)
def test_spec_validation(kwargs):
    with pytest.raises(ValueError):
        inv.InverseSpec(**kwargs)


def test_function_parameter_validation(backend):
    A = np.random.default_rng(15).standard_normal((3, 7))
    bad = [
        lambda: inv.pinv(A, rcond=-1.0),
        lambda: inv.svf(A, 0.0, 15.0),
        lambda: inv.svf(A, 1e-3, -1.0),
        lambda: inv.svf(A, float("nan"), 15.0),
        lambda: inv.dls(A, -0.5),
        lambda: inv.dls(A, float("inf")),
        lambda: inv.dls_variable(A, 0.1, -1.0),
        lambda: inv.dls_variable(A, float("nan"), 0.1),
        lambda: inv.robust_inverse(A, "nope"),
        lambda: inv.robust_inverse(A, "dls", sigma0=1e-3),
        lambda: inv.robust_inverse(A, inv.InverseSpec("dls"), damping=0.1),
        lambda: inv.pinv(np.ones(3)),
        lambda: inv.RobustInverse(inv.InverseSpec("dls"), 3, 7, filtered=True),
    ]
    for f in bad:
        with pytest.raises(ValueError):
            f()
    X, info = inv.robust_inverse(A, "dls", damping=0.1)
    np.testing.assert_allclose(X, inv.dls(A, 0.1)[0])
    assert inv.InverseSpec().method == "svf" and inv.InverseSpec().sigma0 == 5e-7
