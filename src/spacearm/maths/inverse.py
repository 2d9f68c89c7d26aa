"""Singularity-robust inverses of small matrices (paper sec. 3.2-3.4, eqs. 31-35).

All inverses are built from the thin SVD ``A = sum_i s_i u_i v_i^T`` (eq. 31) as
``X = sum_i g(s_i) v_i u_i^T`` with a per-method gain ``g``:

* ``pinv``: ``1/s`` truncated to 0 below ``rcond * s_max`` (Moore-Penrose, eq. 31);
* ``svf``: ``1/f(s)``, ``f(s) = s + 2 s0 / (s^2 + nu s + 2)`` (eqs. 33-34 as corrected in
  notes E13, after Colome and Torras, IROS 2012);
* ``dls``: ``s / (s^2 + lambda^2)`` with fixed damping;
* ``dls_variable``: as ``dls`` with ``lambda^2 = (1 - (s_min/eps)^2) lambda_max^2`` below
  ``s_min < eps`` and 0 above (Nakamura; Maciejewski and Klein).

The C kernel of ``native/svd.c`` (one-sided Jacobi) is used when
:data:`spacearm.native.svd.AVAILABLE` and the size fits (min(m, n) <= 8, max(m, n) <= 32);
otherwise numpy's SVD. Both paths give the same result to rounding. For an *exactly*
rank-deficient ``A`` the SVF inverse is not unique: a zero singular value gets gain ``1/s0``
(notes E13) along a right singular vector that is any unit vector of the null space, so the two
paths may differ there (the products ``X A`` and the projector ``I - X A`` of notes E16 do not
depend on that choice).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np

from spacearm.native import svd as native_svd

__all__ = [
    "METHODS",
    "InverseInfo",
    "InverseSpec",
    "RobustInverse",
    "dls",
    "dls_variable",
    "pinv",
    "robust_inverse",
    "svf",
    "svf_filter",
    "thin_svd",
]

Method = Literal["pinv", "svf", "dls", "dls_variable"]
METHODS: tuple[str, ...] = ("pinv", "svf", "dls", "dls_variable")

#: A modified gain counts as "engaged" when it departs from ``1/s`` by more than this.
ENGAGE_TOL = 1e-3


@dataclass(frozen=True, slots=True, eq=False)
class InverseInfo:
    """Diagnostics of one robust inverse.

    ``singular_values``: the min(m, n) singular values of ``A``, descending (eq. 31);
    ``condition_number``: ``s_max / s_min`` of ``A`` (eq. 32), ``inf`` if ``s_min == 0``;
    ``engaged``: the method changed the plain inverse noticeably. pinv: some ``s_i`` was
    truncated; svf: some ``f(s_i)/s_i - 1 > 1e-3`` (``s_i`` not ``>> s0``, notes E17);
    dls: some ``lambda^2 > 1e-3 s_i^2``; dls_variable: ``lambda > 0``;
    ``kind``: the method name; ``damping``: the ``lambda`` used (0 for pinv and svf).
    """

    singular_values: np.ndarray
    condition_number: float
    engaged: bool
    kind: str
    damping: float = 0.0


def _check(name: str, value: float, *, positive: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v) or v < 0.0 or (positive and v == 0.0):
        need = "> 0" if positive else ">= 0"
        raise ValueError(f"{name} must be finite and {need}, got {value!r}")
    return v


@dataclass(frozen=True, slots=True)
class InverseSpec:
    """Which robust inverse to use and its parameters (validated; ValueError otherwise).

    ``sigma0``, ``nu``: SVF bound and shape factor (eq. 33; paper value s0 = 5e-7, notes E13);
    ``rcond``: pinv truncation; ``damping``: fixed DLS lambda; ``lambda_max``, ``epsilon``:
    variable damping. The damping defaults are not from the paper: scale them to the matrix.
    """

    method: str = "svf"
    sigma0: float = 5e-7
    nu: float = 15.0
    rcond: float = 1e-12
    damping: float = 1e-3
    lambda_max: float = 1e-2
    epsilon: float = 1e-2

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"unknown inverse method {self.method!r}; expected one of {METHODS}")
        for name in ("sigma0", "nu", "rcond", "damping", "lambda_max", "epsilon"):
            value = _check(name, getattr(self, name), positive=name == "sigma0")
            object.__setattr__(self, name, value)

    def params(self) -> tuple[float, ...]:
        """The method's parameters in kernel order (see ``native_svd.InverseWorkspace``)."""
        if self.method == "pinv":
            return (self.rcond,)
        if self.method == "svf":
            return (self.sigma0, self.nu)
        if self.method == "dls":
            return (self.damping,)
        return (self.lambda_max, self.epsilon)


def svf_filter(s: np.ndarray | float, sigma0: float, nu: float) -> np.ndarray:
    """SVF map of eq. 33 / notes E13: ``f(s) = s + 2 s0 / (s^2 + nu s + 2)``.

    ``f(0) = s0``, ``f(s) > s`` for ``s0 > 0``, ``f(s) - s -> 0`` as ``s -> inf``; increasing
    with ``f >= s0`` whenever ``s0 nu < 2`` and ``nu >= sqrt(2)`` (e.g. the paper's values).
    """
    s = np.asarray(s, dtype=float)
    return s + 2.0 * sigma0 / (s * s + nu * s + 2.0)


# --------------------------------------------------------------------------- numpy reference


def _np_gains(method: str, s: np.ndarray, p: tuple[float, ...]) -> tuple[np.ndarray, float, bool]:
    """Gains ``g(s_i)``, damping and engaged flag; mirrors ``sa_robust_inverse``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        if method == "pinv":
            keep = s > p[0] * (s[0] if s.size else 0.0)
            g = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
            return g, 0.0, bool(not keep.all())
        if method == "svf":
            q = s * s + p[1] * s + 2.0
            g = 1.0 / (s + 2.0 * p[0] / q)
            return g, 0.0, bool(np.any(2.0 * p[0] > ENGAGE_TOL * s * q))
        if method == "dls":
            l2 = p[0] * p[0]
            engaged = bool(np.any(l2 > ENGAGE_TOL * s * s))
        else:
            smin = float(s[-1])
            l2 = 0.0 if smin >= p[1] else (1.0 - (smin / p[1]) ** 2) * p[0] * p[0]
            engaged = l2 > 0.0
        d = s * s + l2
        g = np.where(d > 0.0, s / np.where(d > 0.0, d, 1.0), 0.0)
        return g, math.sqrt(l2), engaged


def _np_inverse(
    A: np.ndarray, method: str, p: tuple[float, ...], filtered: bool
) -> tuple[np.ndarray, np.ndarray, float, float, bool, np.ndarray | None]:
    if not np.all(np.isfinite(A)):
        raise np.linalg.LinAlgError("SVD did not converge (non-finite input)")
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    g, lam, engaged = _np_gains(method, s, p)
    X = Vt.T @ (g[:, None] * U.T)
    ahat = (U * svf_filter(s, p[0], p[1])) @ Vt if filtered else None
    cond = float(s[0] / s[-1]) if s[-1] > 0.0 else math.inf
    return X, s, cond, lam, engaged, ahat


# --------------------------------------------------------------------------- dispatch


def _inverse(
    A: np.ndarray, method: str, p: tuple[float, ...], filtered: bool = False
) -> tuple[np.ndarray, InverseInfo, np.ndarray | None]:
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.size == 0:
        raise ValueError(f"expected a non-empty 2-D matrix, got shape {A.shape}")
    m, n = A.shape
    tall = m > n
    if native_svd.AVAILABLE and native_svd.fits(*((n, m) if tall else (m, n))):
        X, s, diag, ahat = native_svd.robust_inverse(A.T if tall else A, method, p, filtered)
        if tall:
            X = X.T.copy()
            ahat = None if ahat is None else ahat.T.copy()
        cond, lam, engaged = float(diag[0]), float(diag[1]), bool(diag[2])
    else:
        X, s, cond, lam, engaged, ahat = _np_inverse(A, method, p, filtered)
    s.flags.writeable = False
    return X, InverseInfo(s, cond, engaged, method, lam), ahat


def thin_svd(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Thin SVD ``A = U diag(S) Vt`` (eq. 31), S descending; C kernel when available.

    For a wide ``A`` rows of ``Vt`` belonging to exactly zero singular values are an arbitrary
    orthonormal completion (numpy's convention too).
    """
    A = np.asarray(A, dtype=float)
    m, n = A.shape
    if native_svd.AVAILABLE and native_svd.fits(*((n, m) if m > n else (m, n))):
        if m > n:
            U, s, Vt = native_svd.svd(A.T)
            return Vt.T.copy(), s, U.T.copy()
        return native_svd.svd(A)
    return np.linalg.svd(A, full_matrices=False)


def pinv(A: np.ndarray, rcond: float = 1e-12) -> tuple[np.ndarray, InverseInfo]:
    """Moore-Penrose pseudoinverse (eq. 31), singular values ``<= rcond * s_max`` dropped."""
    X, info, _ = _inverse(A, "pinv", (_check("rcond", rcond),))
    return X, info


@overload
def svf(
    A: np.ndarray, sigma0: float = ..., nu: float = ..., *, return_filtered: Literal[False] = ...
) -> tuple[np.ndarray, InverseInfo]: ...
@overload
def svf(
    A: np.ndarray, sigma0: float = ..., nu: float = ..., *, return_filtered: Literal[True]
) -> tuple[np.ndarray, InverseInfo, np.ndarray]: ...
def svf(
    A: np.ndarray, sigma0: float = 5e-7, nu: float = 15.0, *, return_filtered: bool = False
) -> tuple[np.ndarray, InverseInfo] | tuple[np.ndarray, InverseInfo, np.ndarray]:
    """Singular value filtering inverse ``A_hat^# = sum v_i u_i^T / f(s_i)`` (eq. 34, notes E13).

    Never truncates: ``||X||_2 <= 1/s0`` (for the usual ``s0 nu < 2``). With
    ``return_filtered`` also returns ``A_hat = U diag(f(s)) V^T`` (eq. 33), e.g. for the
    filtered projector ``I - A_hat^# A`` of notes E16 (which is not a projector).
    """
    p = (_check("sigma0", sigma0, positive=True), _check("nu", nu))
    X, info, ahat = _inverse(A, "svf", p, return_filtered)
    if return_filtered:
        assert ahat is not None
        return X, info, ahat
    return X, info


def dls(A: np.ndarray, damping: float) -> tuple[np.ndarray, InverseInfo]:
    """Damped least squares ``sum s_i/(s_i^2 + l^2) v_i u_i^T = (A^T A + l^2 I)^-1 A^T``.

    ``||X||_2 <= 1/(2 l)``.
    """
    X, info, _ = _inverse(A, "dls", (_check("damping", damping),))
    return X, info


def dls_variable(
    A: np.ndarray, lambda_max: float, epsilon: float
) -> tuple[np.ndarray, InverseInfo]:
    """DLS with variable damping: ``l^2 = (1 - (s_min/eps)^2) l_max^2`` if ``s_min < eps``, else 0.

    Continuous in ``s_min``; equals the plain inverse for ``s_min >= eps``.
    """
    p = (_check("lambda_max", lambda_max), _check("epsilon", epsilon))
    X, info, _ = _inverse(A, "dls_variable", p)
    return X, info


def robust_inverse(
    A: np.ndarray, method: str | InverseSpec = "svf", **params: float
) -> tuple[np.ndarray, InverseInfo]:
    """Uniform entry point: ``method`` in :data:`METHODS` with that method's keyword parameters
    (e.g. ``robust_inverse(A, "dls", damping=0.1)``), or an :class:`InverseSpec`."""
    if isinstance(method, InverseSpec):
        if params:
            raise ValueError("pass either an InverseSpec or keyword parameters, not both")
        X, info, _ = _inverse(A, method.method, method.params())
        return X, info
    funcs = {"pinv": pinv, "svf": svf, "dls": dls, "dls_variable": dls_variable}
    if method not in funcs:
        raise ValueError(f"unknown inverse method {method!r}; expected one of {METHODS}")
    try:
        return funcs[method](A, **params)
    except TypeError as exc:
        raise ValueError(f"bad parameters for {method!r}: {exc}") from None


class RobustInverse:
    """Preallocated robust inverse for hot loops: ``X, engaged = inv(A)`` for m x n ``A``.

    ``X`` is a buffer overwritten by the next call (copy it to keep it). After a call:
    ``singular_values``, ``condition_number``, ``damping``, ``filtered`` (``A_hat`` of eq. 33,
    only with ``filtered=True`` and method svf) and :meth:`info`. Not thread-safe.
    """

    __slots__ = ("spec", "shape", "_ws", "_tall", "_x", "_s", "_diag", "_cdiag", "_ahat", "_np")

    def __init__(self, spec: InverseSpec, m: int, n: int, *, filtered: bool = False) -> None:
        if not isinstance(spec, InverseSpec):
            raise TypeError("spec must be an InverseSpec")
        if m < 1 or n < 1:
            raise ValueError(f"bad shape {(m, n)}")
        if filtered and spec.method != "svf":
            raise ValueError("filtered=True needs method 'svf'")
        self.spec = spec
        self.shape = (m, n)
        self._tall = m > n
        k, w = (n, m) if self._tall else (m, n)
        self._np = not (native_svd.AVAILABLE and native_svd.fits(k, w))
        if self._np:
            self._ws = None
            self._x = np.zeros((n, m))
            self._s = np.zeros(k)
            self._diag = self._cdiag = np.zeros(4)
            self._ahat = np.zeros((m, n)) if filtered else None
        else:
            ws = native_svd.InverseWorkspace(k, w, spec.method, spec.params(), filtered=filtered)
            self._ws = ws
            self._x = ws.x.T if self._tall else ws.x
            self._s = ws.s
            self._diag = ws.diag
            self._cdiag = ws.cdiag
            self._ahat = None if ws.ahat is None else (ws.ahat.T if self._tall else ws.ahat)

    def __call__(self, A: np.ndarray) -> tuple[np.ndarray, bool]:
        ws = self._ws
        if ws is not None:
            if A.shape != self.shape:
                raise ValueError(f"expected shape {self.shape}, got {A.shape}")
            np.copyto(ws.a, A.T if self._tall else A)
            if ws.call() < 0:
                if not np.all(np.isfinite(A)):
                    raise np.linalg.LinAlgError("non-finite matrix given to a robust inverse")
                # Jacobi stalled (exactly rank-deficient noise): LAPACK's SVD, same contract
                return self._call_numpy(A)
            return self._x, self._cdiag[2] != 0.0
        return self._call_numpy(A)

    def _call_numpy(self, A: np.ndarray) -> tuple[np.ndarray, bool]:
        A = np.asarray(A, dtype=float)
        if A.shape != self.shape:
            raise ValueError(f"expected shape {self.shape}, got {A.shape}")
        X, s, cond, lam, engaged, ahat = _np_inverse(
            A, self.spec.method, self.spec.params(), self._ahat is not None
        )
        self._x[...] = X
        self._s[...] = s
        self._diag[:] = (cond, lam, float(engaged), 0.0)
        if ahat is not None:
            self._ahat[...] = ahat
        return self._x, engaged

    @property
    def singular_values(self) -> np.ndarray:
        return self._s

    @property
    def condition_number(self) -> float:
        return float(self._diag[0])

    @property
    def damping(self) -> float:
        return float(self._diag[1])

    @property
    def filtered(self) -> np.ndarray | None:
        return self._ahat

    @property
    def uses_native(self) -> bool:
        """The C kernel computes this inverse (built, and the size fits)."""
        return self._ws is not None

    def info(self) -> InverseInfo:
        """Diagnostics of the last call (copies the singular values)."""
        s = self._s.copy()
        s.flags.writeable = False
        d = self._diag
        return InverseInfo(s, float(d[0]), bool(d[2]), self.spec.method, float(d[1]))
