"""The project explains itself: the notebooks in git (stripped of outputs, importing the library,
with the small-size switch) and a docstring on every public function.

Executing the notebooks is `python -m experiments.notebooks --quick` (CI runs it); these checks
need no kernel."""

import json
import pathlib

import pytest


NOTEBOOKS = sorted((pathlib.Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))
EXPECTED = {"01_paper_walkthrough", "02_design_explorer", "03_optimisation", "04_micro_stage",
            "05_gradients", "06_dynamics", "07_bench"}


def test_the_seven_notebooks_are_there():
    assert {p.stem for p in NOTEBOOKS} == EXPECTED


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_stripped_and_uses_the_library(path):
    nb = json.loads(path.read_text())
    assert nb["nbformat"] == 4
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code, "a notebook without code"
    for k, cell in enumerate(code):
        assert cell.get("outputs") == [], f"code cell {k} of {path.name} has outputs: strip them"
        assert cell.get("execution_count") is None, f"code cell {k} of {path.name} has a count"
    assert "widgets" not in nb.get("metadata", {}), f"{path.name} stores widget state"
    source = "\n".join("".join(c["source"]) for c in code)
    assert "import mechanism as mech" in source
    assert "HEXAFLEX_QUICK" in source, "every notebook has the small-size switch"
    assert "enable_compilation_cache()" in source


def test_every_public_function_has_a_docstring():
    # every public function of the library says what it takes and gives (with units)
    import importlib
    import inspect
    import pkgutil

    import mechanism
    import optimize

    missing = []
    for pkg in (mechanism, optimize):
        for info in pkgutil.walk_packages(pkg.__path__, f"{pkg.__name__}."):
            mod = importlib.import_module(info.name)
            if not (mod.__doc__ or "").strip():
                missing.append(mod.__name__)
            for name, obj in vars(mod).items():
                if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                    continue
                if inspect.isfunction(obj) or inspect.isclass(obj):
                    members = [(name, obj)] + [(f"{name}.{k}", v) for k, v in vars(obj).items()
                                               if inspect.isclass(obj) and not k.startswith("_")
                                               and inspect.isfunction(v)]
                    missing += [f"{mod.__name__}.{n}" for n, o in members
                                if not (o.__doc__ or "").strip()]
    assert not missing, f"public names without a docstring: {missing}"
