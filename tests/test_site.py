"""The documentation site: `mkdocs build --strict` of the repository (the README as its home page,
the API reference by layer from the docstrings, the notebooks), then the built pages opened in
headless Chromium (Debian's chromium): the API page holding `solve_inverse` and a notebook page
with its figures render (a screenshot that is not blank, and the elements present in the DOM).

The notebook page shows an executed notebook: the copies `python -m experiments.notebooks` wrote
where HEXAFLEX_NOTEBOOKS names them (CI's notebooks step), else 04_micro_stage run here (quick)."""

import os
import pathlib
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from helpers import REQUIRE_FE, need, need_package


pytestmark = [pytest.mark.slow, pytest.mark.heavy]   # a notebook run, a build, a browser: ~1 min

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOK = "04_micro_stage"


def chromium():
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    need(path is not None, "Debian's chromium (apt-get install chromium)", REQUIRE_FE)
    return path


def browse(browser, url, *args, timeout=120):
    """Chromium headless on a URL with extra arguments: its stdout (the DOM with --dump-dom)."""
    run = subprocess.run([browser, "--headless=new", "--no-sandbox", "--disable-gpu",
                          "--hide-scrollbars", "--virtual-time-budget=8000", *args, url],
                         capture_output=True, text=True, timeout=timeout)
    assert run.returncode == 0, run.stderr[-2000:]
    return run.stdout


def not_blank(path):
    """A screenshot (PNG) that shows a page: not one colour."""
    from matplotlib import image

    pixels = image.imread(path)
    return pixels.shape[0] > 500 and float(np.std(pixels[..., :3])) > 0.05


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    need_package("mkdocs")
    need_package("mkdocstrings_handlers.python")
    need_package("mkdocs_jupyter")
    folder = tmp_path_factory.mktemp("site")
    executed = os.environ.get("HEXAFLEX_NOTEBOOKS")
    if not executed or not (pathlib.Path(executed) / f"{NOTEBOOK}.ipynb").is_file():
        executed = folder / "notebooks"
        subprocess.run([sys.executable, "-m", "experiments.notebooks", "--quick", "--no-progress",
                        "--only", NOTEBOOK, "--out", str(executed)], cwd=ROOT, check=True,
                       capture_output=True, timeout=900)
    env = {**os.environ, "HEXAFLEX_NOTEBOOKS": str(executed), "NO_MKDOCS_2_WARNING": "1"}
    build = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d",
                            str(folder / "site")], cwd=ROOT, env=env, capture_output=True,
                           text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-3000:]
    return folder / "site"


def test_the_site_builds_strict_with_every_layer_and_notebook(site):
    for layer in ("core", "model", "beams", "compliant", "analysis", "verify", "bench", "plot",
                  "optimize"):
        assert (site / "api" / layer / "index.html").is_file(), layer
    notebooks = sorted(p.stem for p in (ROOT / "notebooks").glob("*.ipynb"))
    assert all((site / "notebooks" / n / "index.html").is_file() for n in notebooks)
    assert "Headline results" in (site / "index.html").read_text()      # the README's


def test_the_api_page_of_solve_inverse_renders(site, tmp_path):
    browser = chromium()
    page = (site / "api" / "compliant" / "index.html").as_uri()
    dom = browse(browser, page, "--dump-dom")
    anchor = 'id="mechanism.compliant.equilibrium.solve_inverse"'
    assert anchor in dom
    after = dom[dom.index(anchor):]
    # its signature and its docstring's sections, as rendered
    assert "solve_inverse" in after[:3000] and "Parameters" in after[:20000]
    assert re.search(r"target|pose", after[:20000])
    shot = tmp_path / "api.png"
    browse(browser, page, "--window-size=1280,1600", f"--screenshot={shot}")
    assert not_blank(shot)


def test_a_notebook_page_renders_with_its_figures(site, tmp_path):
    browser = chromium()
    page = (site / "notebooks" / NOTEBOOK / "index.html").as_uri()
    dom = browse(browser, page, "--dump-dom")
    figures = re.findall(r'<img[^>]+src="data:image/png;base64,', dom)
    assert len(figures) >= 1, "no figure on the executed notebook's page"
    assert "Traceback" not in dom
    shot = tmp_path / "notebook.png"
    browse(browser, page, "--window-size=1280,1600", f"--screenshot={shot}")
    assert not_blank(shot)
