"""The native registry (spacearm.native.registry): every native function is paired with its
reference and with tests that compare them, and the twin is loaded.

Fails when ``SPACEARM_NATIVE=on`` and a build is missing (the loader raises on import);
skipped per entry with ``off`` (nothing loaded to compare) and, with ``auto``, when a build
is missing.
"""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest
from helpers.native import require

from spacearm.native import loader
from spacearm.native.registry import REGISTRY

ROOT = Path(__file__).resolve().parents[2]
TESTS = ROOT / "tests"
SRC = ROOT / "src" / "spacearm"


def resolve(dotted: str):
    mod, _, attr = dotted.partition(":")
    obj = importlib.import_module(mod)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def test_names_unique():
    names = [e.name for e in REGISTRY]
    assert len(names) == len(set(names))
    symbols = [s for e in REGISTRY for s in e.symbols]
    assert len(symbols) == len(set(symbols)), "a native symbol is in two entries"


@pytest.mark.parametrize("entry", REGISTRY, ids=[e.name for e in REGISTRY])
def test_reference_and_binding_resolve(entry):
    assert callable(resolve(entry.reference))
    assert resolve(entry.binding) is not None


@pytest.mark.parametrize("entry", REGISTRY, ids=[e.name for e in REGISTRY])
def test_parity_tests_exist(entry):
    assert entry.tests, f"{entry.name}: no test compares it with its reference"
    for ref in entry.tests:
        path, _, func = ref.partition("::")
        tree = ast.parse((TESTS / path).read_text())
        defs = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
        assert func in defs, f"{entry.name}: {ref} not found"


@pytest.mark.parametrize("entry", REGISTRY, ids=[e.name for e in REGISTRY])
def test_native_twin_is_loaded(entry):
    if entry.module == "kernels":
        lib = loader.kernels()
        require(lib is not None, "spacearm.native._kernels")
        for sym in entry.symbols:
            assert hasattr(lib, sym), f"{sym} missing from the C kernels"
    else:
        mod = loader.pinfast()
        require(mod is not None, "spacearm.native._pinfast")
        for sym in entry.symbols:
            owner, _, name = sym.rpartition(".")
            obj = getattr(mod, owner) if owner else mod
            assert hasattr(obj, name), f"{sym} missing from the C++ extension"


def _python_sources() -> str:
    """The package's Python code, less the registry itself (it names every symbol)."""
    registry = SRC / "native" / "registry.py"
    return "\n".join(p.read_text() for p in SRC.rglob("*.py") if p != registry)


def test_every_called_kernel_symbol_is_registered():
    c_src = "".join((SRC / "native" / f).read_text() for f in ("kernels.c", "svd.c"))
    structs = set(re.findall(r"struct (sa_[a-z0-9_]+)", c_src))
    called = set(re.findall(r"\b(sa_[a-z0-9_A-Z]+)\b", _python_sources())) - structs
    assert called, "no kernel call found: the pattern is wrong"
    known = {s for e in REGISTRY if e.module == "kernels" for s in e.symbols}
    assert called - known == set(), "C kernels called without a registry entry"


def test_every_cpp_method_is_registered():
    """Every method of every C++ type (``Type.method``) and every module function of the
    extension belongs to an entry."""
    cpp = (SRC / "native" / "pinfast.cpp").read_text()
    methods = set()
    for owner, body in re.findall(r"PyMethodDef (\w+)_methods\[\] = \{(.*?)\{nullptr", cpp,
                                  re.S):
        for name in re.findall(r'\{"([a-z_]+)",\s*reinterpret_cast<PyCFunction>', body):
            methods.add(name if owner == "module" else f"{owner}.{name}")
    known = {s for e in REGISTRY if e.module == "pinfast" for s in e.symbols}
    assert {"Engine.advance", "servo_tick", "Loop.run"} <= methods, "method tables not found"
    assert methods - known == set(), "C++ functions without a registry entry"


def test_engage_tolerance_is_one_value():
    """The C kernels' SA_ENGAGE_TOL (native/svf.h) is the reference's ENGAGE_TOL."""
    import ctypes

    from spacearm.maths.inverse import ENGAGE_TOL

    lib = loader.kernels()
    require(lib is not None, "spacearm.native._kernels")
    fn = lib.sa_engage_tol
    fn.restype = ctypes.c_double
    assert fn() == ENGAGE_TOL
