"""The shared ctypes handle of the C kernels (``spacearm.native._kernels``, from ``kernels.c``
and ``svd.c``); ``lib`` is None without them (see :mod:`.loader` for the switch).

Every caller keeps a reference (numpy) path beside its kernel call, paired in
:mod:`.registry` and held to the same numbers by the parity tests.
"""

from __future__ import annotations

import ctypes

from spacearm.native import loader

lib: ctypes.CDLL | None = loader.kernels()

if lib is not None:
    lib.sa_inv3.restype = ctypes.c_double


def symbol(name: str):
    """The C kernel ``name`` (a ctypes function), or None when the kernels are not in use
    (not built, or ``SPACEARM_NATIVE=off``) or lack it: the one test of "is this native
    function in use" every caller makes."""
    return getattr(lib, name, None) if lib is not None else None


def ptr(a) -> ctypes.c_void_p:
    """A ctypes pointer to a numpy array's data (the array must outlive its use)."""
    return ctypes.c_void_p(a.ctypes.data)
