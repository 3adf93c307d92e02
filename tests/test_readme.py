"""The README's Python examples run as written: every ```python block, in order, as one script in
a fresh Python (the blocks build on each other: the design, pose and load of the first), in an
empty folder (the examples write b.json). A block that names something the library no longer
has fails here, not in a newcomer's hands."""

import os
import pathlib
import re
import subprocess
import sys

import pytest
from helpers import need_package

from mechanism import cache


ROOT = pathlib.Path(__file__).resolve().parents[1]
DONE = "the README's examples ran"


SKIP = "# not run by tests/test_readme.py"


def readme_blocks(skipped: bool = False) -> list:
    """The README's ```python blocks, in order: those it runs, or (skipped=True) those marked as
    too costly to run here (their first line starts with SKIP, and says where they are checked)."""
    blocks = re.findall(r"^```python\n(.*?)^```", (ROOT / "README.md").read_text(), re.S | re.M)
    return [b for b in blocks if b.startswith(SKIP) == skipped]


def test_the_skipped_examples_name_what_the_library_has():
    # a block left out of the run still compiles, and every name it imports exists
    import ast
    import importlib

    skipped = readme_blocks(skipped=True)
    assert len(skipped) <= 1, "run the README's examples; leave out only the costliest"
    for block in skipped:
        for node in ast.walk(ast.parse(block)):
            if isinstance(node, ast.ImportFrom):
                module = importlib.import_module(node.module)
                missing = [a.name for a in node.names if not hasattr(module, a.name)]
                assert not missing, (node.module, missing)


def test_the_readme_has_its_examples():
    blocks = readme_blocks()
    assert len(blocks) >= 5, len(blocks)
    assert all(block.strip() for block in blocks)


@pytest.mark.slow
@pytest.mark.heavy   # 9 min on 2 cores: the optimisation's and the gradient check's compiles
def test_the_readme_examples_run(tmp_path):
    need_package("ipywidgets")   # the explorer's widget (the notebooks extra)
    script = "\n".join(readme_blocks()) + f"\nprint({DONE!r})\n"
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT),
           "HEXAFLEX_CACHE_DIR": str(cache.program_folder().parent)}   # the suite's cache
    run = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=1800)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.strip().splitlines()[-1] == DONE
    assert (tmp_path / "b.json").is_file()
