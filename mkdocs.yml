site_name: hexaflex
site_description: Differentiable design of large-stroke flexure-hinge parallel positioners, in JAX
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocs-jupyter:
      execute: false
      include: ["*.ipynb"]
      include_source: true
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            # the docstrings name parameters together ("config, model: ...") and carry their
            # types in the text (units, shapes), not in annotations
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Conventions: conventions.md
  - Results: experiments/README.md
  - Notebooks:
      - The paper, walked through: notebooks/01_paper_walkthrough.ipynb
      - The design explorer: notebooks/02_design_explorer.ipynb
      - Optimisation: notebooks/03_optimisation.ipynb
      - The micro stage: notebooks/04_micro_stage.ipynb
      - Gradients: notebooks/05_gradients.ipynb
      - Dynamics: notebooks/06_dynamics.ipynb
      - On the bench: notebooks/07_bench.ipynb
  - API reference (by layer):
      - core: api/core.md
      - the model: api/model.md
      - beams: api/beams.md
      - compliant: api/compliant.md
      - analysis: api/analysis.md
      - verify: api/verify.md
      - bench: api/bench.md
      - plot: api/plot.md
      - optimize: api/optimize.md
