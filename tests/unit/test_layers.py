"""The package's folders are layers and every import points down (docs/architecture.md).

Every ``import`` of every module is checked, lazy ones inside functions and type-only ones
under ``TYPE_CHECKING`` included: a module may import its own layer or a lower one, never a
higher one. A new folder must be added to :data:`LAYERS` (and to the picture in
docs/architecture.md) before its modules pass.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "src" / "spacearm"

#: Bottom to top. ``base`` is the version (``_version``), ``errors`` and the declaration of
#: every input (``inputs``); ``entry`` the command
#: line, the notebook API (``api``) and the package root's ``__init__``, whose ``spacearm.run``
#: imports the API on first use.
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    ("base", ("spacearm._version", "spacearm.errors", "spacearm.inputs")),
    ("native", ("spacearm.native",)),
    ("maths", ("spacearm.maths",)),
    ("telemetry", ("spacearm.telemetry",)),
    ("model", ("spacearm.model",)),
    ("planners", ("spacearm.planners",)),
    ("plant", ("spacearm.plant",)),
    ("control", ("spacearm.control",)),
    ("config", ("spacearm.config",)),
    ("runners", ("spacearm.runners",)),
    ("monitor", ("spacearm.monitor",)),
    ("rt", ("spacearm.rt",)),
    ("experiments", ("spacearm.experiments",)),
    ("entry", ("spacearm", "spacearm.cli", "spacearm.__main__", "spacearm.api")),
]


def layer_of(module: str) -> int:
    """Index in :data:`LAYERS` of a module (the longest matching prefix wins)."""
    best, best_len = None, -1
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best_len:
                # the bare package prefix "spacearm" matches only itself
                if p == "spacearm" and module != "spacearm":
                    continue
                best, best_len = i, len(p)
    if best is None:
        raise LookupError(f"{module}: in no declared layer (add its folder to LAYERS)")
    return best


def module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module) of every spacearm import in ``path``."""
    return imports_in(path.read_text(), module_name(path), path.name == "__init__.py")


def imports_in(source: str, mod: str, is_pkg: bool) -> list[tuple[int, str]]:
    """(line, absolute module) of every spacearm import in the source of module ``mod``."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "spacearm"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "spacearm":
                continue
            # "from spacearm.x import y" may import the module spacearm.x.y
            for a in node.names:
                sub = f"{target}.{a.name}"
                sub_path = PKG.parent / Path(*sub.split("."))
                is_mod = sub_path.with_suffix(".py").exists() or (sub_path / "__init__.py").exists()
                out.append((node.lineno, sub if is_mod else target))
    return out


MODULES = sorted(p for p in PKG.rglob("*.py"))


def test_every_module_is_in_a_layer():
    for p in MODULES:
        layer_of(module_name(p))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PKG)))
def test_imports_point_down(path):
    me = module_name(path)
    mine = layer_of(me)
    upward = [f"{path.relative_to(ROOT)}:{line}: {me} ({LAYERS[mine][0]}) imports {target} "
              f"({LAYERS[layer_of(target)][0]})"
              for line, target in imports_of(path) if layer_of(target) > mine]
    assert not upward, "imports pointing up:\n" + "\n".join(upward)


def upward(source: str, mod: str, is_pkg: bool = False) -> list[str]:
    mine = layer_of(mod)
    return [t for _, t in imports_in(source, mod, is_pkg) if layer_of(t) > mine]


def test_the_checker_sees_upward_imports():
    """The checker itself: lazy, relative and type-only upward imports are all reported."""
    lazy = "def f():\n    from spacearm.runners.plan import plan_scenario\n"
    assert upward(lazy, "spacearm.maths.attitude") == ["spacearm.runners.plan"]
    rel = "from ..rt import executive\n"
    assert upward(rel, "spacearm.model.robot") == ["spacearm.rt.executive"]
    typing = "if TYPE_CHECKING:\n    from spacearm.control.servo import JointServo\n"
    assert upward(typing, "spacearm.plant.dynamics") == ["spacearm.control.servo"]
    down = "from spacearm.maths.attitude import quat_mul\nimport spacearm.errors\n"
    assert upward(down, "spacearm.control.central") == []


def test_architecture_doc_lists_the_layers():
    doc = (ROOT / "docs" / "architecture.md").read_text()
    for name, _ in LAYERS:
        assert f"`{name}`" in doc or f"{name}/" in doc, f"docs/architecture.md misses {name}"
