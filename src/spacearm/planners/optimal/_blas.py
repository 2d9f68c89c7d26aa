"""Run small dense linear algebra on one BLAS thread.

The optimisation's matrices are tiny (tens of rows): OpenBLAS's worker threads only add
synchronisation, and on a loaded 2-core machine they made SLSQP's iterations ~10x slower
(measured: 2.4 s against 0.24 s for Example 1). :func:`single_thread_blas` sets the thread
count of every OpenBLAS loaded in the process (numpy's and scipy's copies) to 1 for the block
and restores it after (what ``threadpoolctl`` does; Linux, a no-op elsewhere).
"""

from __future__ import annotations

import ctypes
from collections.abc import Iterator
from contextlib import contextmanager

_libs: list[tuple[ctypes.CDLL, str]] | None = None


def _openblas_libs() -> list[tuple[ctypes.CDLL, str]]:
    global _libs
    if _libs is not None:
        return _libs
    found: list[tuple[ctypes.CDLL, str]] = []
    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:
            paths = {line.split()[-1] for line in fh if "openblas" in line.lower()}
    except OSError:
        paths = set()
    for p in sorted(paths):
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        for prefix in ("scipy_openblas_", "openblas_", "scipy_"):
            for suffix in ("64_", ""):
                name = f"{prefix}set_num_threads{suffix}"
                if hasattr(lib, name) and hasattr(lib, name.replace("set_", "get_")):
                    found.append((lib, name))
                    break
            else:
                continue
            break
    _libs = found
    return found


@contextmanager
def single_thread_blas() -> Iterator[None]:
    """Inside the block, OpenBLAS uses one thread."""
    libs = _openblas_libs()
    old = []
    for lib, name in libs:
        get = getattr(lib, name.replace("set_", "get_"))
        get.restype = ctypes.c_int
        old.append(get())
        getattr(lib, name)(1)
    try:
        yield
    finally:
        for (lib, name), n in zip(libs, old, strict=True):
            getattr(lib, name)(n)
