"""TP-RNS with SVF in one C call (``sa_tprns_svf`` in ``native/kernels.c``), used by :class:`TPRNS`.

The kernel computes what ``TPRNS.solve`` + ``Planner.diagnose`` compute with
``inverse="svf"`` (eq. 41; residuals R1, R2; singular values of I_M, J_M, J_M P with the exact
projector; singularity flag; "engaged"), equal to rounding (tests/parity/test_fast_tprns.py).

The ctypes arguments are built once: pointers to the workspace's I_S, I_M, J_S, J_M (bound on
first use of a workspace and re-bound when another one, or other arrays, are passed), to
preallocated input vectors (``w_b``, ``x_dot``, ``L0``, ``x0_dot`` are copied in with
``np.copyto``) and to the planner's :class:`PlanResult` arrays, so a step costs a few copies
and one foreign call. Not thread-safe (like the planner itself).

With the C++ extension and a workspace whose momentum pass is native (``ws.pinfast``), the same
kernel runs from C++ instead (``spacearm.native._pinfast.Tprns``, bound once per workspace):
:meth:`FastTPRNS.step` without the copies, and :meth:`FastTPRNS.plan` - the momentum quantities
and the step in one call, the planning cycle with no Python in it. Same inputs, same kernel:
the same numbers bit for bit (tests/parity/test_fast_tprns.py).
"""

from __future__ import annotations

import ctypes

import numpy as np

from spacearm.native import kernels, loader

__all__ = ["AVAILABLE", "MAX_N", "MIN_N", "FastTPRNS", "fits"]

_fn = kernels.symbol("sa_tprns_svf")
if _fn is not None:
    _fn.restype = ctypes.c_int
#: True when the compiled kernel is loaded (not with ``SPACEARM_NATIVE=off``).
AVAILABLE: bool = _fn is not None
_pinfast = loader.pinfast() if AVAILABLE else None
#: the C++ binding of the kernel to a native workspace (None without the extension)
_Tprns = getattr(_pinfast, "Tprns", None) if _pinfast is not None else None
_RESULT_ARRAYS = ("dq", "R1", "R2", "sv_I_M", "sv_J_M", "sv_J_M_P")
MIN_N = 3
MAX_N = 32
_WS_ARRAYS = ("I_S", "I_M", "J_S", "J_M")


def fits(n: int) -> bool:
    """True if the kernel handles ``n`` joints (3 <= n <= 32)."""
    return MIN_N <= n <= MAX_N


def _usable(a, shape: tuple[int, int]) -> bool:
    """Can the kernel read ``a`` in place (row-major float64 of that shape)?"""
    return (
        isinstance(a, np.ndarray)
        and a.dtype == np.float64
        and a.shape == shape
        and a.flags.c_contiguous
        and a.flags.aligned
    )


class FastTPRNS:
    """The C path of one :class:`~spacearm.planners.tprns.TPRNS` planner (inverse "svf")."""

    __slots__ = (
        "planner", "n", "_wb", "_xd", "_L0", "_x0", "_flags", "_out", "_consts", "_rank_tol",
        "_ws", "_src", "_copies", "_head", "_args", "_dirty_wb", "_dirty_L0", "_dirty_x0",
        "_fused_ws", "_fused",
    )

    def __init__(self, planner) -> None:
        if not AVAILABLE:
            raise RuntimeError("compiled kernels are not available")
        n = planner.n
        if not fits(n):
            raise ValueError(f"the TP-RNS kernel needs {MIN_N} <= n <= {MAX_N}, got {n}")
        if planner.params.inverse != "svf":
            raise ValueError("the TP-RNS kernel implements inverse='svf' only")
        self.planner = planner
        self.n = n
        self._wb = np.zeros(3)
        self._xd = np.zeros(3)
        self._L0 = np.zeros(3)
        self._x0 = np.zeros(3)
        self._dirty_wb = self._dirty_L0 = self._dirty_x0 = False
        self._flags = (ctypes.c_int * 2)()
        res = planner.result
        for a in (res.dq, res.R1, res.R2, res.sv_I_M, res.sv_J_M, res.sv_J_M_P):
            assert _usable(a, a.shape) and a.ndim == 1
        P = kernels.ptr
        self._out = (P(res.dq), P(res.R1), P(res.R2), P(res.sv_I_M), P(res.sv_J_M),
                     P(res.sv_J_M_P), self._flags)
        # the same inverse parameters as the planner's RobustInverse objects
        spec_I, spec_J = planner.inv_I.spec, planner.inv_J.spec
        self._consts = (ctypes.c_double(spec_I.sigma0), ctypes.c_double(spec_J.sigma0),
                        ctypes.c_double(spec_I.nu))
        assert spec_I.nu == spec_J.nu
        self._rank_tol = None
        self._ws = None
        self._src: tuple = ()
        self._copies: tuple = ()
        self._head: tuple = ()
        self._args: tuple = ()
        self._fused_ws = None
        self._fused = None

    def fused(self, ws):
        """The C++ kernel call bound to the native workspace ``ws`` (``_pinfast.Tprns``:
        ``plan(state, w_b, x_dot)``, ``step(w_b, x_dot, L0, x0_dot)``), or None when ``ws``
        has no native momentum pass or the extension is missing."""
        if ws is self._fused_ws:
            return self._fused
        fused = None
        native = getattr(ws, "pinfast", None)
        if _Tprns is not None and native is not None:
            res = self.planner.result
            spec_I, spec_J = self.planner.inv_I.spec, self.planner.inv_J.spec
            fused = _Tprns(native, spec_I.sigma0, spec_J.sigma0, spec_I.nu,
                           self.planner.reactionless, self.planner.params, res,
                           {k: getattr(res, k) for k in _RESULT_ARRAYS})
        self._fused_ws, self._fused = ws, fused
        return fused

    def plan(self, ws, state, w_b, x_dot):
        """``ws.compute(state)`` and :meth:`step` (``L0 = x0_dot = 0``) in one C++ call; None
        when ``ws`` is not native (the caller then computes and steps)."""
        fused = self._fused if ws is self._fused_ws else self.fused(ws)
        if fused is None:
            return None
        try:
            return fused.plan(state, w_b, x_dot)
        except (TypeError, ValueError, BufferError):  # not float64-contiguous vectors
            return fused.plan(state, np.ascontiguousarray(w_b, dtype=float),
                              np.ascontiguousarray(x_dot, dtype=float))

    def _bind(self, ws) -> bool:
        """Take pointers to ``ws``'s arrays (or to copies when they are not row-major float64).
        False if the shapes do not fit (the caller then takes the numpy path)."""
        n = self.n
        src, ptrs, copies = [], [], []
        for name in _WS_ARRAYS:
            a = getattr(ws, name, None)
            shape = (3, n) if name in ("I_M", "J_M") else (3, 3)
            if np.shape(a) != shape:
                return False
            if not _usable(a, shape):
                buf = np.zeros(shape)
                copies.append((buf, a))
                a_ptr = buf
            else:
                a_ptr = a
            src.append(a)
            ptrs.append(kernels.ptr(a_ptr))
        P = kernels.ptr
        self._ws = ws
        self._src = tuple(src)
        self._copies = tuple(copies)
        self._rank_tol = None  # rebuild the argument tuple at the next step
        self._head = (ctypes.c_int(n), *ptrs, P(self._wb), P(self._xd), P(self._L0),
                      P(self._x0), *self._consts)
        return True

    def step(self, ws, w_b, x_dot, L0, x0_dot):
        """One planning step into ``planner.result``; None if ``ws`` does not fit the kernel."""
        fused = self._fused if ws is self._fused_ws else self.fused(ws)
        if fused is not None:
            try:
                return fused.step(w_b, x_dot, L0, x0_dot)
            except (TypeError, ValueError, BufferError):  # not float64-contiguous: copies
                pass
        src = self._src
        if (ws is not self._ws or ws.I_M is not src[1] or ws.J_M is not src[3]
                or ws.I_S is not src[0] or ws.J_S is not src[2]):
            if not self._bind(ws):
                return None
        for dst, a in self._copies:
            np.copyto(dst, a)
        planner = self.planner
        if planner.reactionless:  # eqs. 20, 30: w_b = 0
            if self._dirty_wb:
                self._wb.fill(0.0)
                self._dirty_wb = False
        else:
            np.copyto(self._wb, w_b)
            self._dirty_wb = True
        np.copyto(self._xd, x_dot)
        if L0 is None:
            if self._dirty_L0:
                self._L0.fill(0.0)
                self._dirty_L0 = False
        else:
            np.copyto(self._L0, L0)
            self._dirty_L0 = True
        if x0_dot is None:
            if self._dirty_x0:
                self._x0.fill(0.0)
                self._dirty_x0 = False
        else:
            np.copyto(self._x0, x0_dot)
            self._dirty_x0 = True
        rank_tol = planner.params.rank_tol
        if rank_tol != self._rank_tol:  # read per step, as Planner.diagnose does
            self._rank_tol = rank_tol
            self._args = (*self._head, ctypes.c_double(rank_tol), *self._out)
        if _fn(*self._args) < 0:
            raise np.linalg.LinAlgError("SVD did not converge (non-finite input?)")
        res = planner.result
        flags = self._flags
        res.singularity = flags[0]
        res.inverse_engaged = flags[1] != 0
        return res
