"""The one loader of spacearm's compiled code, and the one switch that governs it.

``SPACEARM_NATIVE`` (environment, read once at import):

* ``auto`` (default): use a compiled module when it is built and loads, else the reference
  (numpy / Pinocchio Python) path;
* ``on``: the compiled modules are required: asking for a missing one raises
  :class:`NativeUnavailable` (the CLI turns it into one line, exit status 2), so nothing falls
  back silently (CI runs the suite so);
* ``off``: never load them; every caller runs its reference path.

Two compiled modules exist (built from the sources beside this file):

* ``spacearm.native._kernels`` - plain C (``kernels.c``, ``svd.c``) loaded with ctypes,
  built by ``setup.py`` (``pip install -e .``);
* ``spacearm.native._pinfast`` - C++ over Pinocchio's C++ API (``pinfast.cpp``, pybind11-free
  CPython extension), built by ``build_pinfast.py``; it is refused unless it was compiled
  against the Pinocchio version that is imported (the ABI of Model / Data).

Which reference function each native function stands in for: :mod:`spacearm.native.registry`.
"""

from __future__ import annotations

import ctypes
import importlib
import importlib.util
import os
from types import ModuleType

from spacearm.errors import NativeUnavailable

__all__ = ["MODE", "MODES", "NativeUnavailable", "kernels", "kernels_path", "pinfast", "status"]

MODES = ("auto", "on", "off")


def _mode() -> str:
    raw = os.environ.get("SPACEARM_NATIVE", "auto").strip().lower() or "auto"
    if raw not in MODES:
        raise NativeUnavailable(
            f"SPACEARM_NATIVE={raw!r}: expected one of {', '.join(MODES)}")
    return raw


MODE: str = _mode()
_missing: dict[str, str] = {}
_cache: dict[str, object] = {}


def _unavailable(name: str, why: str) -> None:
    _missing[name] = why
    if MODE == "on":
        raise NativeUnavailable(
            f"SPACEARM_NATIVE=on but {name} is unavailable ({why}); build it with "
            "'make install' (or set SPACEARM_NATIVE=auto)")


def kernels_path() -> str | None:
    """The file of ``spacearm.native._kernels`` (None when off or not built)."""
    if MODE == "off":
        return None
    spec = importlib.util.find_spec("spacearm.native._kernels")
    if spec is None or not spec.origin:
        _unavailable("spacearm.native._kernels", "not built")
        return None
    return spec.origin


def kernels() -> ctypes.CDLL | None:
    """The shared ctypes handle of the C kernels, or None (see the module doc)."""
    if "kernels" not in _cache:
        path = kernels_path()
        lib = None
        if path is not None:
            try:
                lib = ctypes.CDLL(path)
            except OSError as exc:  # a broken build
                _unavailable("spacearm.native._kernels", str(exc))
        _cache["kernels"] = lib
    return _cache["kernels"]  # type: ignore[return-value]


def pinfast() -> ModuleType | None:
    """The C++ extension ``spacearm.native._pinfast``, or None (see the module doc)."""
    if "pinfast" not in _cache:
        mod = None
        if MODE != "off":
            try:
                mod = importlib.import_module("spacearm.native._pinfast")
            except ImportError as exc:  # not built, or its libraries are gone
                _unavailable("spacearm.native._pinfast", f"not built or not loadable: {exc}")
            if mod is not None:
                import pinocchio

                built = getattr(mod, "PINOCCHIO_VERSION", None)
                if built != pinocchio.__version__:
                    mod = None
                    _unavailable("spacearm.native._pinfast",
                                 f"built against Pinocchio {built}, "
                                 f"running {pinocchio.__version__}")
        _cache["pinfast"] = mod
    return _cache["pinfast"]  # type: ignore[return-value]


def status() -> dict[str, object]:
    """The switch, what loaded and why the rest did not (for ``robot info`` and tests)."""
    k, p = kernels(), pinfast()
    return {"mode": MODE, "kernels": k is not None, "pinfast": p is not None,
            "missing": dict(_missing)}
