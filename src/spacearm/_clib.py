"""Load the compiled kernels (``spacearm._kernels``) for ctypes calls; ``lib`` is None without.

The kernels are optional: every caller has a numpy path that gives the same numbers (tested).
Set ``SPACEARM_NO_KERNELS=1`` to force the numpy paths.
"""

from __future__ import annotations

import ctypes
import importlib.util
import os

lib: ctypes.CDLL | None = None

if not os.environ.get("SPACEARM_NO_KERNELS"):
    _spec = importlib.util.find_spec("spacearm._kernels")
    if _spec is not None and _spec.origin:
        try:
            lib = ctypes.CDLL(_spec.origin)
        except OSError:  # pragma: no cover - a broken build falls back to numpy
            lib = None

if lib is not None:
    lib.sa_inv3.restype = ctypes.c_double


def ptr(a) -> ctypes.c_void_p:
    """A ctypes pointer to a numpy array's data (the array must outlive its use)."""
    return ctypes.c_void_p(a.ctypes.data)
