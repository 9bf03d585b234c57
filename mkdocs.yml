# The documentation site: `pip install -e ".[docs]"`, then `mkdocs build --strict` (or `mkdocs serve`).
# The build reads only this repository and the site loads nothing from elsewhere: the equations are
# typeset by the KaTeX bundled in docs/vendor/katex (its source and license beside it).
site_name: amorsyn
site_description: Amortized synthesis of constrained physical designs through a differentiable surrogate
docs_dir: docs
# build/ is ignored by git, so a local build leaves the work tree clean
site_dir: build/site
strict: true

theme:
  name: material
  # system fonts: the pages need no web font
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: light mode

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            # the docstrings cross-reference with Sphinx roles (:func:`x`); shown as code
            extensions:
              - scripts/griffe_roles.py
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_if_no_docstring: false
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight:
      anchor_linenums: true
  - pymdownx.inlinehilite
  - pymdownx.arithmatex:
      generic: true
  # docs/changelog.md includes CHANGELOG.md from the repository root; a missing file fails the build
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

extra_javascript:
  - vendor/katex/katex.min.js
  - javascripts/math.js

extra_css:
  - vendor/katex/katex.min.css

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - Problems:
      - Results overview: results.md
      - Ballistic: problems/ballistic.md
      - Soft robot: problems/soft-robot.md
      - Extruder path: problems/extruder-path.md
      - EngiBench: problems/engibench.md
  - Tutorials:
      - The ball toy: tutorials/ball-toy.md
      - Your own problem: tutorials/your-own-problem.md
      - Printing a drawing: tutorials/fiber-printing.md
  - Guides:
      - Adding a problem: adding-a-problem.md
      - Reproducing the paper: reproducing.md
      - Running on Dask: dask.md
      - Dataset format and integrity: data-integrity.md
      - Shipped models: shipped-models.md
      - Studio: studio.md
      - Studio API: studio-api.md
      - Verified synthesis: verified-synthesis.md
      - Architecture: architecture.md
  - Notes:
      - Ballistic: notes/ballistic.md
      - Soft robot: notes/soft-robot.md
      - Extruder path: notes/extruder-path.md
      - EngiBench: notes/engibench.md
      - EngiBench ThermoElastic2D: notes/engibench-second.md
      - Verified synthesis: notes/verified-synthesis.md
      - Studio speed: notes/studio.md
      - Reproducing: notes/reproducing.md
  - CLI reference: cli.md
  - Changelog: changelog.md
  - API reference:
      - api/index.md
      - Problem contract: api/problem.md
      - Data: api/data.md
      - Networks and training: api/training.md
      - Judging: api/evaluation.md
      - Storage and pipeline: api/pipeline.md
      - Extending: api/extending.md
      - Shipped problems: api/problems.md
      - EngiBench adapter: api/engibench.md
      - Printing: api/printing.md
      - Studio: api/studio.md

hooks:
  - scripts/mkdocs_hooks.py
