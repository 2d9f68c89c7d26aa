"""ctypes bindings of the small-SVD kernels in ``svd.c`` (compiled into
``spacearm.native._kernels``).

``AVAILABLE`` is False when the extension is missing (or ``SPACEARM_NATIVE=off``); callers
then fall back to numpy (see :mod:`spacearm.maths.inverse`). The workspaces hold C-contiguous
float64 buffers and precomputed pointers so that a call costs one ``np.copyto`` plus one ctypes call
(~1 us for a 3 x 7 matrix, against ~8.5 us for ``np.linalg.svd``). They are not thread-safe:
use one per thread.
"""

from __future__ import annotations

import ctypes
import threading

import numpy as np

from spacearm.native import loader

__all__ = [
    "AVAILABLE",
    "MAX_M",
    "MAX_N",
    "METHOD_CODES",
    "InverseWorkspace",
    "SvdWorkspace",
    "fits",
    "robust_inverse",
    "svd",
]

MAX_M = 8
MAX_N = 32
#: Method codes of ``sa_job.method`` in ``native/svd.c``.
METHOD_CODES = {"pinv": 0, "svf": 1, "dls": 2, "dls_variable": 3}

_c_int = ctypes.c_int
_c_double = ctypes.c_double
_c_void_p = ctypes.c_void_p


class _Job(ctypes.Structure):
    """Mirror of ``struct sa_job`` in ``native/svd.c``."""

    _fields_ = [
        ("m", _c_int),
        ("n", _c_int),
        ("method", _c_int),
        ("flags", _c_int),
        ("params", _c_double * 4),
        ("A", _c_void_p),
        ("X", _c_void_p),
        ("S", _c_void_p),
        ("U", _c_void_p),
        ("Vt", _c_void_p),
        ("Ahat", _c_void_p),
        ("diag", _c_void_p),
    ]


def _load() -> ctypes.CDLL | None:
    path = loader.kernels_path()
    if path is None:
        return None
    try:
        lib = ctypes.CDLL(path)
        lib.sa_svd.argtypes = [_c_int, _c_int, _c_void_p, _c_void_p, _c_void_p, _c_void_p]
        lib.sa_svd.restype = _c_int
        lib.sa_filtered_pinv.argtypes = [_c_int, _c_int] + [_c_void_p] * 5
        lib.sa_filtered_pinv.restype = None
        lib.sa_robust_inverse.argtypes = [_c_void_p]
        lib.sa_robust_inverse.restype = _c_int
        lib.sa_pinv_svf.argtypes = [_c_int, _c_int, _c_void_p, _c_double, _c_double]
        lib.sa_pinv_svf.argtypes += [_c_void_p, _c_void_p]
        lib.sa_pinv_svf.restype = _c_int
        lib.sa_max_m.restype = _c_int
        lib.sa_max_n.restype = _c_int
        if (lib.sa_max_m(), lib.sa_max_n()) != (MAX_M, MAX_N):
            return None
        # Second handle without argtypes: calls with prebuilt ctypes objects skip the
        # per-argument from_param conversion (~0.25 us saved on a 6-argument call).
        raw = ctypes.CDLL(path)
        raw.sa_svd.restype = _c_int
    except (OSError, AttributeError, TypeError) as exc:
        loader._unavailable("spacearm.native._kernels (svd)", str(exc))
        return None
    return lib, raw


_libs = _load()
_lib, _raw = _libs if _libs is not None else (None, None)
AVAILABLE: bool = _lib is not None


def fits(m: int, n: int) -> bool:
    """True if the kernels handle an m x n matrix (1 <= m <= 8, m <= n <= 32)."""
    return 1 <= m <= MAX_M and m <= n <= MAX_N


def _ptr(a: np.ndarray) -> ctypes.c_void_p:
    return _c_void_p(a.ctypes.data)


def _require(m: int, n: int) -> None:
    if _lib is None:
        raise RuntimeError("spacearm.native._kernels is not available")
    if not fits(m, n):
        raise ValueError(f"kernel sizes are 1 <= m <= {MAX_M}, m <= n <= {MAX_N}; got {m} x {n}")


class SvdWorkspace:
    """Preallocated thin SVD of m x n matrices (m <= n): ``U, S, Vt = ws(A)``.

    The returned arrays are views of the workspace buffers (overwritten by the next call).
    Rows of ``Vt`` for exactly zero singular values are an orthonormal completion (see
    ``sa_svd``). ``sweeps`` holds the Jacobi sweep count of the last call.
    """

    __slots__ = ("shape", "a", "u", "s", "vt", "sweeps", "_args", "_fn")

    def __init__(self, m: int, n: int) -> None:
        _require(m, n)
        self.shape = (m, n)
        self.a = np.zeros((m, n))
        self.u = np.zeros((m, m))
        self.s = np.zeros(m)
        self.vt = np.zeros((m, n))
        self.sweeps = 0
        ptrs = (_ptr(self.a), _ptr(self.u), _ptr(self.s), _ptr(self.vt))
        self._args = (_c_int(m), _c_int(n), *ptrs)
        self._fn = _raw.sa_svd

    def __call__(self, A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if A.shape != self.shape:
            raise ValueError(f"expected shape {self.shape}, got {A.shape}")
        np.copyto(self.a, A)
        rc = self._fn(*self._args)
        self.sweeps = rc
        if rc < 0:
            raise np.linalg.LinAlgError("SVD did not converge (non-finite input?)")
        return self.u, self.s, self.vt


class InverseWorkspace:
    """Preallocated robust inverse X (n x m) of m x n matrices (m <= n) by ``sa_robust_inverse``.

    ``method`` is one of ``METHOD_CODES``; ``params`` as in ``sa_job``: pinv ``(rcond,)``, svf
    ``(sigma0, nu)``, dls ``(damping,)``, dls_variable ``(lambda_max, epsilon)``. After
    ``X = ws(A)``: ``s`` singular values, ``diag = [cond, damping, engaged, sweeps]``, and with
    ``svd=True`` / ``filtered=True`` also ``u``, ``vt`` / ``ahat`` (the SVF matrix A_hat). All
    are buffers overwritten by the next call. ``ws.call()`` runs the kernel on ``ws.a`` in place.
    ``cdiag`` is the ctypes view of ``diag`` (indexing it returns Python floats, faster).
    """

    __slots__ = ("shape", "a", "x", "s", "u", "vt", "ahat", "diag", "cdiag", "job", "_ref", "_fn")

    def __init__(
        self,
        m: int,
        n: int,
        method: str = "svf",
        params: tuple[float, ...] = (5e-7, 15.0),
        *,
        svd: bool = False,
        filtered: bool = False,
    ) -> None:
        _require(m, n)
        self.shape = (m, n)
        self.a = np.zeros((m, n))
        self.x = np.zeros((n, m))
        self.s = np.zeros(m)
        self.cdiag = (_c_double * 4)()
        self.diag = np.frombuffer(self.cdiag, dtype=np.float64)
        self.u = np.zeros((m, m)) if svd else None
        self.vt = np.zeros((m, n)) if svd else None
        self.ahat = np.zeros((m, n)) if filtered else None
        job = _Job()
        job.m, job.n = m, n
        job.A, job.X, job.S = self.a.ctypes.data, self.x.ctypes.data, self.s.ctypes.data
        job.diag = self.diag.ctypes.data
        job.U = self.u.ctypes.data if svd else None
        job.Vt = self.vt.ctypes.data if svd else None
        job.Ahat = self.ahat.ctypes.data if filtered else None
        self.job = job
        self.set_method(method, params)
        self._ref = _c_void_p(ctypes.addressof(job))
        self._fn = _lib.sa_robust_inverse

    def set_method(self, method: str, params: tuple[float, ...]) -> None:
        """Select the inverse (no validation beyond the method name: see InverseSpec)."""
        try:
            self.job.method = METHOD_CODES[method]
        except KeyError:
            raise ValueError(f"unknown method {method!r}") from None
        if len(params) > 4:
            raise ValueError("at most 4 parameters")
        for i in range(4):
            self.job.params[i] = float(params[i]) if i < len(params) else 0.0

    def call(self) -> int:
        """Run the kernel on the current contents of ``self.a``; returns the C return code."""
        return self._fn(self._ref)

    def __call__(self, A: np.ndarray) -> np.ndarray:
        if A.shape != self.shape:
            raise ValueError(f"expected shape {self.shape}, got {A.shape}")
        np.copyto(self.a, A)
        if self._fn(self._ref) < 0:
            raise np.linalg.LinAlgError("SVD did not converge (non-finite input?)")
        return self.x


_local = threading.local()


def _workspace(m: int, n: int, filtered: bool) -> InverseWorkspace:
    cache = getattr(_local, "cache", None)
    if cache is None:
        cache = _local.cache = {}
    key = (m, n, filtered)
    ws = cache.get(key)
    if ws is None:
        ws = cache[key] = InverseWorkspace(m, n, svd=False, filtered=filtered)
    return ws


def svd(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Thin SVD of a wide matrix with the C kernel (per-thread cached workspace); returns new
    arrays (U, S, Vt)."""
    m, n = A.shape
    cache = getattr(_local, "svd", None)
    if cache is None:
        cache = _local.svd = {}
    ws = cache.get((m, n))
    if ws is None:
        ws = cache[(m, n)] = SvdWorkspace(m, n)
    u, s, vt = ws(A)
    return u.copy(), s.copy(), vt.copy()


def robust_inverse(
    A: np.ndarray, method: str, params: tuple[float, ...], filtered: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """One-shot robust inverse of a wide m x n matrix with a per-thread cached workspace.

    Returns new arrays ``(X, S, diag, A_hat or None)``; no parameter validation here.
    """
    m, n = A.shape
    ws = _workspace(m, n, filtered)
    ws.set_method(method, params)
    x = ws(A)
    ahat = ws.ahat.copy() if filtered else None
    return x.copy(), ws.s.copy(), ws.diag.copy(), ahat
