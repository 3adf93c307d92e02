"""The packages' module maps are complete and true: the map in each package's docstring
("Module map (module: the concept it holds):", one line per module, dotted below a subpackage:
`core.batching`) names exactly the package's modules, subpackages' included, each once, and
every module it names imports."""

import ast
import importlib
import pathlib
import re

import pytest


ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGES = ("mechanism", "optimize")   # experiments/__init__.py holds no map


def module_map(package: str) -> list:
    """The module names of the map in the package's docstring, in order (read from the source, so
    a package that fails to import still shows its map)."""
    doc = ast.get_docstring(ast.parse((ROOT / package / "__init__.py").read_text()), clean=False)
    lines = (doc or "").splitlines()
    starts = [k for k, line in enumerate(lines) if line.startswith("Module map")]
    assert len(starts) == 1, f"{package}'s docstring has {len(starts)} 'Module map' headers"
    names = []
    for line in lines[starts[0] + 1:]:
        if not line.strip():
            break
        entry = re.match(r"    ([\w.]+)(\s{2,}|$)", line)   # an entry; deeper lines continue one
        if entry:
            names.append(entry.group(1))
        else:
            assert line.startswith("     "), f"{package}'s map: not an entry: {line!r}"
    return names


def modules(package: str) -> set:
    """The package's modules, dotted relative to it (`core.batching`), subpackages included."""
    return {".".join(p.relative_to(ROOT / package).with_suffix("").parts)
            for p in (ROOT / package).rglob("*.py") if p.stem != "__init__"}


@pytest.mark.parametrize("package", PACKAGES)
def test_the_map_names_every_module_once(package):
    names = module_map(package)
    assert len(names) == len(set(names)), f"{package}'s map names a module twice: {names}"
    mapped, present = set(names), modules(package)
    assert mapped == present, (f"{package}/__init__.py's module map: missing "
                               f"{sorted(present - mapped)}, "
                               f"no such module {sorted(mapped - present)}")


@pytest.mark.parametrize("package", PACKAGES)
def test_every_mapped_module_imports(package):
    for name in module_map(package):
        importlib.import_module(f"{package}.{name}")
