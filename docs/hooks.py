"""mkdocs hook: the site's pages that live elsewhere in the repository, added at the paths the
README's links use (one home for each text: the README is the home page, experiments/README.md
the results, the notebooks the notebook pages).

The notebooks come executed (with their outputs and figures) from HEXAFLEX_NOTEBOOKS, the folder
`python -m experiments.notebooks --out` wrote (default results/notebooks where it exists); without
one, the committed notebooks (no outputs) are shown.
"""

import os
import pathlib

from mkdocs.structure.files import File


ROOT = pathlib.Path(__file__).resolve().parents[1]


def _add(files, config, src_uri, path):
    files.append(File.generated(config, src_uri, abs_src_path=str(path)))


def on_files(files, config):
    _add(files, config, "index.md", ROOT / "README.md")
    _add(files, config, "experiments/README.md", ROOT / "experiments" / "README.md")
    for figure in sorted((ROOT / "experiments" / "figures").glob("*.png")):
        _add(files, config, f"experiments/figures/{figure.name}", figure)
    # docs/notebooks/ links the committed notebooks (so that mkdocs-jupyter, which sees the files
    # before this hook, renders them); their executed copies, where there are any, are read instead
    executed = pathlib.Path(os.environ.get("HEXAFLEX_NOTEBOOKS", ROOT / "results" / "notebooks"))
    for file in files:
        copy = executed / pathlib.PurePosixPath(file.src_uri).name
        if file.src_uri.startswith("notebooks/") and copy.is_file():
            file.abs_src_path = str(copy)
    return files
