"""The package's folders are layers, every import points down and no import goes round in a
circle (docs/architecture.md).

Every ``import`` of every module is checked, lazy ones inside functions and type-only ones
under ``TYPE_CHECKING`` included: a module may import its own layer or a lower one, never a
higher one. A new folder must be added to :data:`LAYERS` (and to the picture in
docs/architecture.md) before its modules pass.

Within a layer, the modules' run-time imports (every ``import`` anywhere in a module,
function bodies included; only those inside an ``if TYPE_CHECKING:`` block left out, which
never run) must form no circle: a strongly connected component of more than one module
fails, naming its modules and the imports that close it. A module importing another both
under ``TYPE_CHECKING`` and at run time (say, inside a function) is a run-time edge. The
package ``__init__`` that Python runs before a submodule is not an edge of its own: only
what a module's import statements name.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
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
    # the monitor serves any MonitorSource and replays logs: it needs the telemetry schema and
    # the robot's scene, never a planner, the plant, the controllers, a scenario or a runner
    ("monitor", ("spacearm.monitor",)),
    ("planners", ("spacearm.planners",)),
    ("plant", ("spacearm.plant",)),
    ("control", ("spacearm.control",)),
    ("config", ("spacearm.config",)),
    ("runners", ("spacearm.runners",)),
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


def module_name(path: Path, src: Path = PKG.parent) -> str:
    """Dotted name of the module at ``path`` under the source root ``src``."""
    rel = path.relative_to(src).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module) of every spacearm import in ``path``."""
    return imports_in(path.read_text(), module_name(path), path.name == "__init__.py")


def _is_type_checking(test: ast.expr) -> bool:
    """``if TYPE_CHECKING:`` or ``if typing.TYPE_CHECKING:``."""
    return ((isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
            or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))


def _import_nodes(node: ast.AST, type_only: bool = False
                  ) -> Iterable[tuple[ast.Import | ast.ImportFrom, bool]]:
    """Every import statement in ``node`` (functions, classes, branches included) and
    whether it sits in the body of an ``if TYPE_CHECKING:`` (whose ``else`` runs)."""
    if isinstance(node, (ast.Import, ast.ImportFrom)):
        yield node, type_only
    elif isinstance(node, ast.If) and _is_type_checking(node.test):
        for child in node.body:
            yield from _import_nodes(child, True)
        for child in node.orelse:
            yield from _import_nodes(child, type_only)
    else:
        for child in ast.iter_child_nodes(node):
            yield from _import_nodes(child, type_only)


def imports_in(source: str, mod: str, is_pkg: bool, src: Path = PKG.parent,
               run_time: bool = False) -> list[tuple[int, str]]:
    """(line, absolute module) of every import of the module's own top-level package in
    the source of module ``mod`` (found under the source root ``src``); with ``run_time``
    only those that run (not in an ``if TYPE_CHECKING:`` block)."""
    top = mod.split(".")[0]
    out = []
    for node, type_only in _import_nodes(ast.parse(source)):
        if run_time and type_only:
            continue
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == top]
            continue
        if node.level:
            base = mod.split(".") if is_pkg else mod.split(".")[:-1]
            base = base[: len(base) - (node.level - 1)]
            target = ".".join(base + ([node.module] if node.module else []))
        else:
            target = node.module or ""
        if target.split(".")[0] != top:
            continue
        # "from spacearm.x import y" may import the module spacearm.x.y
        for a in node.names:
            sub = f"{target}.{a.name}"
            sub_path = src / Path(*sub.split("."))
            is_mod = sub_path.with_suffix(".py").exists() or (sub_path / "__init__.py").exists()
            out.append((node.lineno, sub if is_mod else target))
    return out


def import_graph(pkg: Path, run_time: bool = True) -> dict[str, dict[str, tuple[Path, int]]]:
    """The run-time import graph of the package at ``pkg`` (with ``run_time=False`` also the
    imports under ``TYPE_CHECKING``): module -> {imported module of the package: (file, line)
    of the first import}."""
    src = pkg.parent
    paths = {module_name(p, src): p for p in sorted(pkg.rglob("*.py"))}
    graph: dict[str, dict[str, tuple[Path, int]]] = {m: {} for m in paths}
    for m, p in paths.items():
        for line, target in imports_in(p.read_text(), m, p.name == "__init__.py", src,
                                       run_time=run_time):
            if target in paths and target != m:
                graph[m].setdefault(target, (p, line))
    return graph


def circles(graph: dict[str, dict[str, tuple[Path, int]]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def describe(comp: list[str], graph: dict[str, dict[str, tuple[Path, int]]],
             root: Path = ROOT) -> str:
    """A circle's modules and the imports that close it (file:line)."""
    lines = [f"circle of {len(comp)} modules: {', '.join(comp)}"]
    for a in comp:
        for b, (p, line) in sorted(graph[a].items()):
            if b in comp:
                where = p.relative_to(root) if p.is_relative_to(root) else p
                lines.append(f"  {where}:{line}: {a} imports {b}")
    return "\n".join(lines)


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
    # the monitor sits below the run machinery: a test stand-in that needs a scenario or a
    # planner (the old FakeSource) belongs in tests/helpers, not in the package
    run = ("from spacearm.config.scenario import load_scenario\n"
           "def f():\n    from spacearm.planners.registry import PLANNERS\n")
    assert upward(run, "spacearm.monitor.source") == ["spacearm.config.scenario",
                                                      "spacearm.planners.registry"]
    assert upward("from spacearm.model.scene import robot_scene\n",
                  "spacearm.monitor.replay") == []


def test_architecture_doc_lists_the_layers():
    doc = (ROOT / "docs" / "architecture.md").read_text()
    for name, _ in LAYERS:
        assert f"`{name}`" in doc or f"{name}/" in doc, f"docs/architecture.md misses {name}"


def test_no_import_circles():
    """The run-time imports of the package form no circle (lazy ones included)."""
    graph = import_graph(PKG)
    found = circles(graph)
    assert not found, "run-time import circles:\n" + "\n".join(
        describe(c, graph) for c in found)


#: Circles closed only by type-only imports (``TYPE_CHECKING``: no run-time circle), left as
#: they are: the modules import each other's classes for their annotations. Exactly these:
#: a new one fails, and one that goes away must be taken off the list.
TYPE_ONLY_CIRCLES = [
    # momentum and pinmap annotate with the robot that builds them
    ["spacearm.model.momentum", "spacearm.model.pinmap", "spacearm.model.robot"],
    # the C++ twins annotate with the Python tasks and task set they stand in for
    ["spacearm.runners.dynamic", "spacearm.runners.tasks", "spacearm.runners.tasks_native"],
]


def test_type_only_circles_are_the_known_ones():
    graph = import_graph(PKG, run_time=False)
    found = circles(graph)
    assert found == TYPE_ONLY_CIRCLES, "import circles (type-only imports included):\n" + \
        "\n".join(describe(c, graph) for c in found if c not in TYPE_ONLY_CIRCLES)


def _package(root: Path, files: dict[str, str]) -> Path:
    pkg = root / "circ"
    pkg.mkdir(parents=True)
    for name, text in {"__init__.py": "", **files}.items():
        (pkg / name).write_text(text)
    return pkg


def test_the_checker_sees_lazy_circles(tmp_path):
    """The checker itself: a circle closed by a function-level import is found and named;
    one closed only under ``TYPE_CHECKING`` is not a run-time circle, but a module that also
    imports lazily what it imports under ``TYPE_CHECKING`` closes one."""
    lazy = _package(tmp_path / "lazy", {
        "a.py": "from circ.b import g\n\n\ndef f():\n    return g()\n",
        "b.py": "def g():\n    from . import a\n    return a\n",
    })
    graph = import_graph(lazy)
    assert circles(graph) == [["circ.a", "circ.b"]]
    text = describe(["circ.a", "circ.b"], graph, tmp_path)
    assert "circ.a, circ.b" in text and "lazy/circ/b.py:2: circ.b imports circ.a" in text

    typing_only = _package(tmp_path / "typing", {
        "a.py": "from circ.b import g\n",
        "b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                "    from circ.a import X\nelse:\n    X = None\ndef g(): ...\n",
    })
    assert circles(import_graph(typing_only)) == []

    both = _package(tmp_path / "both", {
        "a.py": "import circ.b\n",
        "b.py": "import typing\nif typing.TYPE_CHECKING:\n    from circ.a import X\n"
                "def g():\n    from circ.a import X\n    return X\n",
    })
    assert circles(import_graph(both)) == [["circ.a", "circ.b"]]

    orelse = _package(tmp_path / "else", {
        "a.py": "import circ.b\n",
        "b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    pass\n"
                "else:\n    import circ.a\n",
    })
    assert circles(import_graph(orelse)) == [["circ.a", "circ.b"]]
