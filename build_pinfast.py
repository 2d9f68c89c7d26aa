"""Build the optional C++ extension ``spacearm.native._pinfast``
(``src/spacearm/native/pinfast.cpp``).

Usage: ``python build_pinfast.py [--quiet] [--check]`` with the project's interpreter (the one
that has ``pin`` installed). Everything is found from the installed packages at build time:

* Pinocchio (``pin`` / ``libpinocchio``), Boost (``cmeel-boost``), the URDF headers
  (``cmeel-urdfdom-headers``) and Eigen (``cmeel-eigen``) under the ``cmeel.prefix`` folder of
  site-packages (``cmeel.prefix/include``, ``include/eigen3``, ``include/urdfdom_headers``);
* the compile definitions of Pinocchio's installed CMake config
  (``lib/cmake/pinocchio/pinocchioTargets.cmake``: INTERFACE_COMPILE_DEFINITIONS of
  ``pinocchio_headers``, ``pinocchio_default`` and ``pinocchio_parsers``), less the
  collision / coal ones that this module does not need;
* ``-lpinocchio_default -lpinocchio_parsers`` with an rpath to that ``lib`` folder;
* the C kernels ``kernels.c`` and ``svd.c`` (compiled with the C compiler, ``CC`` or ``gcc``,
  as ``setup.py`` compiles them for ``spacearm.native._kernels``), so that the fused paths
  (momentum quantities, planner, central and joint tasks, offline loop) run the very kernels
  of the ctypes paths.

No ``-march=native``: Eigen's alignment (and so the layout of Pinocchio's Model / Data) must
match the compiled library. The output is ``src/spacearm/native/_pinfast<EXT_SUFFIX>``, written
atomically. The build is optional: on any failure this script prints why and exits 1 (0 with
``--optional``), and :mod:`spacearm.plant.dynamics_native` falls back to the Python path.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent
SRC = ROOT / "src" / "spacearm" / "native" / "pinfast.cpp"
OUT_DIR = ROOT / "src" / "spacearm" / "native"
#: the C kernels linked into the extension too (its fused paths call them): the same files and
#: flags as setup.py's ``_kernels``, without the CPython module stub, hidden
C_SOURCES = (OUT_DIR / "kernels.c", OUT_DIR / "svd.c")
C_FLAGS = ["-O3", "-std=c99", "-fPIC", "-fvisibility=hidden", "-ffp-contract=off",
           "-DSA_NO_PYTHON", "-DSA_EXPORT="]
# defines that pull in coal (collision) headers / ABI we do not use
_SKIP_DEFINES = {"PINOCCHIO_WITH_COLLISION", "PINOCCHIO_WITH_HPP_FCL"}
# what pinocchio 4.1.0's pinocchioTargets.cmake says, should the file be missing
_FALLBACK_DEFINES = [
    "BOOST_MPL_LIMIT_LIST_SIZE=30",
    "BOOST_MPL_LIMIT_VECTOR_SIZE=30",
    "BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
    "BOOST_FUSION_INVOKE_MAX_ARITY=12",
    "PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION",
    "PINOCCHIO_WITH_URDFDOM",
    "PINOCCHIO_URDFDOM_HEADERS_MAJOR_VERSION=3",
    "PINOCCHIO_URDFDOM_HEADERS_MINOR_VERSION=0",
    "PINOCCHIO_URDFDOM_HEADERS_PATCH_VERSION=0",
]


class BuildError(RuntimeError):
    pass


def cmeel_prefix() -> Path:
    """The ``cmeel.prefix`` folder that holds the installed Pinocchio."""
    cands = []
    for key in ("purelib", "platlib"):
        cands.append(Path(sysconfig.get_paths()[key]) / "cmeel.prefix")
    cands += [Path(p) / "cmeel.prefix" for p in sys.path if p]
    for c in cands:
        if (c / "include" / "pinocchio" / "config.hpp").is_file():
            return c
    raise BuildError("no cmeel.prefix/include/pinocchio (pip install pin)")


def pinocchio_defines(prefix: Path) -> list[str]:
    """INTERFACE_COMPILE_DEFINITIONS of the pinocchio targets we use, from the cmake config."""
    f = prefix / "lib" / "cmake" / "pinocchio" / "pinocchioTargets.cmake"
    if not f.is_file():
        return list(_FALLBACK_DEFINES)
    text = f.read_text()
    out: list[str] = []
    for target in ("pinocchio_headers", "pinocchio_default", "pinocchio_parsers"):
        m = re.search(
            r"set_target_properties\(pinocchio::" + target + r" PROPERTIES(.*?)\n\)",
            text,
            re.S,
        )
        if not m:
            continue
        d = re.search(r'INTERFACE_COMPILE_DEFINITIONS "([^"]*)"', m.group(1))
        if not d:
            continue
        for item in d.group(1).split(";"):
            item = item.strip()
            if not item or "$<" in item or item.split("=")[0] in _SKIP_DEFINES:
                continue
            if item not in out:
                out.append(item)
    return out or list(_FALLBACK_DEFINES)


def c_commands(tmp: Path) -> tuple[list[list[str]], list[str]]:
    """The commands compiling :data:`C_SOURCES` into objects under ``tmp``, and the objects."""
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if not cc:
        raise BuildError("no C compiler (gcc / cc); set CC")
    cmds, objs = [], []
    for src in C_SOURCES:
        obj = tmp / (src.stem + ".o")
        cmds.append([*shlex.split(cc), *C_FLAGS, "-c", str(src), "-o", str(obj)])
        objs.append(str(obj))
    return cmds, objs


def command(out: Path, objects: list[str] | None = None) -> list[str]:
    prefix = cmeel_prefix()
    inc = prefix / "include"
    lib = prefix / "lib"
    eigen = inc / "eigen3"
    if not (eigen / "Eigen" / "Core").is_file():
        raise BuildError(f"no Eigen headers in {eigen} (pip install cmeel-eigen)")
    urdf_h = inc / "urdfdom_headers"
    if not (urdf_h / "urdf_model" / "model.h").is_file():
        raise BuildError(f"no urdf_model headers in {urdf_h} (pip install cmeel-urdfdom-headers)")
    for name in ("libpinocchio_default.so", "libpinocchio_parsers.so"):
        if not (lib / name).exists():
            raise BuildError(f"no {name} in {lib}")
    cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
    if not cxx:
        raise BuildError("no C++ compiler (g++ / c++); set CXX")
    py_inc = sysconfig.get_paths()["include"]
    if not (Path(py_inc) / "Python.h").is_file():
        raise BuildError(f"no Python.h in {py_inc} (install the Python development headers)")
    cmd = [*shlex.split(cxx), "-O3", "-std=c++17", "-DNDEBUG", "-fPIC", "-shared"]
    # no FMA contraction: the servo must round exactly like numpy's separate operations
    cmd += ["-fvisibility=hidden", "-w", "-ffp-contract=off"]
    cmd += [f"-D{d}" for d in pinocchio_defines(prefix)]
    cmd += [f"-I{py_inc}", f"-I{inc}", f"-I{eigen}", f"-I{urdf_h}"]
    cmd += [str(SRC), *(objects or []), "-o", str(out)]
    cmd += [f"-L{lib}", "-lpinocchio_default", "-lpinocchio_parsers", f"-Wl,-rpath,{lib}"]
    return cmd


def build(quiet: bool = False) -> Path:
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    target = OUT_DIR / f"_pinfast{suffix}"
    fd, tmp = tempfile.mkstemp(prefix="._pinfast.", suffix=suffix, dir=OUT_DIR)
    os.close(fd)
    tmp_path = Path(tmp)
    objdir = Path(tempfile.mkdtemp(prefix="._pinfast.", dir=OUT_DIR))
    try:
        c_cmds, objects = c_commands(objdir)
        cmd = command(tmp_path, objects)
        t0 = time.perf_counter()
        for c in [*c_cmds, cmd]:
            if not quiet:
                print(" ".join(shlex.quote(x) for x in c))
            r = subprocess.run(c, capture_output=True, text=True)
            if r.returncode != 0:
                raise BuildError(f"compiler failed ({r.returncode}):\n{r.stderr[-4000:]}")
        tmp_path.chmod(0o755)
        os.replace(tmp_path, target)
        if not quiet:
            print(f"built {target} in {time.perf_counter() - t0:.1f} s")
        return target
    finally:
        if tmp_path.exists():
            tmp_path.unlink()
        shutil.rmtree(objdir, ignore_errors=True)


def check() -> None:
    """Import the fresh module in a subprocess and step zhou2017 once."""
    code = (
        "import numpy as np; from spacearm.native import _pinfast;"
        "from spacearm.model import SpaceRobot;"
        "r = SpaceRobot.builtin('zhou2017'); e = _pinfast.Engine(r.urdf_text);"
        "q = np.zeros(e.nq); q[6] = 1.0; v = np.zeros(e.nv); v[3] = 0.1;"
        "e.advance(q, v, np.ones(e.n), 1e-3, 1, None); assert np.all(np.isfinite(q)); print('ok')"
    )
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    if r.returncode != 0 or "ok" not in r.stdout:
        raise BuildError(f"the built module does not work:\n{r.stderr[-4000:]}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--check", action="store_true", help="import and step once after building")
    ap.add_argument("--optional", action="store_true", help="exit 0 even if the build fails")
    args = ap.parse_args()
    try:
        build(quiet=args.quiet)
        if args.check:
            check()
    except (BuildError, OSError) as exc:
        msg = f"build_pinfast: not built ({exc}); the Python dynamics path is used"
        print(msg, file=sys.stderr)
        return 0 if args.optional else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
