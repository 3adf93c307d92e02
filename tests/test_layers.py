"""The package in layers: every import inside `mechanism` goes to its own layer or one below it
(read from the import graph of the source), the `mech.<module>` aliases reach every module,
the source digest of the stored programs covers the subpackages, and the wheel ships them."""

import ast
import os
import pathlib
import shutil
import subprocess
import sys

import pytest

import mechanism as mech
from mechanism.core import cache


ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "mechanism"
# bottom up; the top-level modules sit in "model" (design data, geometry, rigid kinematics),
# except plot, the last layer
ORDER = ("core", "model", "beams", "compliant", "analysis", "verify", "bench", "plot")


def layer_of(module: str) -> str:
    """The layer of a module named relative to the package (`core.batching`, `design`)."""
    head = module.split(".")[0]
    if "." in module:
        return head
    return "plot" if module == "plot" else "model"


def imports_of(path: pathlib.Path) -> set:
    """The package's modules that a source file imports (relative and absolute imports, lazy
    ones inside functions included), named relative to the package."""
    here = path.relative_to(PACKAGE).with_suffix("").parts[:-1]     # its subpackage, or ()
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(here[:len(here) - (node.level - 1)]) if node.level > 1 else list(here)
                if node.level - 1 > len(here):
                    raise AssertionError(f"{path}: import above the package")
                parts = base + (node.module.split(".") if node.module else [])
            elif node.module and node.module.split(".")[0] == "mechanism":
                parts = node.module.split(".")[1:]
            else:
                continue
            for alias in node.names:
                candidates = [parts + [alias.name], parts]
                for c in candidates:
                    if c and (PACKAGE.joinpath(*c).with_suffix(".py").is_file()):
                        found.add(".".join(c))
                        break
    return found


def test_imports_only_go_down_the_layers():
    files = [p for p in PACKAGE.rglob("*.py") if p.name != "__init__.py"]
    assert len(files) > 40
    upward = []
    for path in files:
        module = ".".join(path.relative_to(PACKAGE).with_suffix("").parts)
        for target in imports_of(path):
            if ORDER.index(layer_of(target)) > ORDER.index(layer_of(module)):
                upward.append(f"{module} ({layer_of(module)}) imports {target} "
                              f"({layer_of(target)})")
    assert not upward, upward


def test_the_import_graph_reader_sees_an_upward_import(tmp_path):
    # the check above can fail: a core module that imports the compliant layer is caught
    folder = tmp_path / "core"
    folder.mkdir()
    probe = PACKAGE / "core" / "_probe_for_test_layers.py"
    probe.write_text("from ..compliant import equilibrium\nfrom ..design import Design\n")
    try:
        assert imports_of(probe) == {"compliant.equilibrium", "design"}
    finally:
        probe.unlink()


# the modules `import mechanism as mech` reached as mech.<name> before the layers (notebooks,
# experiments and users' scripts use them), the modules of optional extras too (imported when
# first named)
ALIASES = ("batching beam cache calibration clearance collision condensation design design_file "
           "equilibrium export fe frame frame_solve geometry gradcheck implicit kinematics limb "
           "linalg linear_model macro_micro maps mass measurements modes newton plot prbm "
           "progress pytree realtime realtime_c reference rotation section solid solid_mesh "
           "solution tolerance units workspace").split()


def test_every_module_keeps_its_alias():
    where = {p.stem: p for p in PACKAGE.rglob("*.py") if p.name != "__init__.py"}
    for name in ALIASES:
        assert getattr(mech, name).__file__ == str(where[name]), name


def test_the_source_digest_covers_the_subpackages(tmp_path):
    copy = tmp_path / "mechanism"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = cache.source_digest(copy)
    assert before == cache.source_digest(PACKAGE)
    edited = copy / "compliant" / "equilibrium.py"
    edited.write_text(edited.read_text() + "\n# an edit\n")
    assert cache.source_digest(copy) != before


@pytest.mark.slow
def test_the_wheel_holds_every_subpackage(tmp_path):
    # a wheel built from the project's files, unpacked into a folder of its own: every module of
    # both packages imports from there (not from the work tree)
    wheels, target = tmp_path / "wheels", tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                    "-q", "-w", str(wheels), str(ROOT)], check=True, cwd=tmp_path)
    (wheel,) = wheels.glob("hexaflex-*.whl")
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                    str(target), str(wheel)], check=True, cwd=tmp_path)
    code = ("import importlib, pkgutil, mechanism, optimize\n"
            "names = [i.name for p in (mechanism, optimize)\n"
            "         for i in pkgutil.walk_packages(p.__path__, p.__name__ + '.')]\n"
            "files = [importlib.import_module(n).__file__ for n in names]\n"
            "print(len(names), sum(f.startswith(sys.argv[1]) for f in files))\n")
    env = {**os.environ, "PYTHONPATH": str(target)}
    out = subprocess.run([sys.executable, "-c", "import sys\n" + code, str(target)], check=True,
                         capture_output=True, text=True, cwd=tmp_path, env=env).stdout.split()
    names, inside = int(out[-2]), int(out[-1])
    assert names >= 55 and inside == names, out


def test_every_program_of_the_library_compiles_through_batching_jit():
    """The library's programs compile with the toolkit's compiler options (`batching.jit`): a
    plain `jax.jit` in `mechanism` or `optimize` (outside batching itself) would compile at
    other options."""
    plain = []
    for path in sorted([*PACKAGE.rglob("*.py"), *(ROOT / "optimize").rglob("*.py")]):
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Attribute) and node.attr == "jit"
                    and isinstance(node.value, ast.Name) and node.value.id == "jax"):
                plain.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert plain and all(p.startswith("mechanism/core/batching.py:") for p in plain), plain


def test_no_test_imports_an_experiment():
    """Experiments are thin scripts over the library: a test runs one as a user does
    (`helpers.run_experiment`, a fresh Python), it never imports one."""
    found = []
    for path in sorted((ROOT / "tests").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            found += [f"{path.name}:{node.lineno}" for n in names
                      if n.split(".")[0] == "experiments"]
    assert not found, found
