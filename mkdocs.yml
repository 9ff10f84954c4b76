# The documentation site: `make docs` builds it into build/docs with warnings as errors (--strict).
# The command reference is generated from jou's argument parser and the notebooks page's results are
# read from the README (which `make report` rewrites) at build time (tools/docs_hooks.py), so neither
# can drift from its source; the notebooks are rendered with their committed outputs (mkdocs-jupyter, not
# re-executed: docs/notebooks-rendered links to notebooks/).
site_name: jou
site_description: How uncertain is a wheeled robot's odometry? Bags and a reference to a calibrated model.
docs_dir: docs
site_dir: build/docs
strict: true
use_directory_urls: false
theme:
  name: material
  features:
    - content.code.copy
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Setup reference: setup.md
  - Commands: commands.md
  - Troubleshooting: troubleshooting.md
  - Notebooks:
      - The notebooks: notebooks.md
      - 01 Sensor characterisation: notebooks-rendered/01_sensor_characterization.ipynb
      - 02 Vive vs Leica: notebooks-rendered/02_vive_vs_leica.ipynb
      - 03 Error statistics: notebooks-rendered/03_error_statistics.ipynb
      - 04 Quadratic fit: notebooks-rendered/04_quadratic_fit.ipynb
      - 05 Model validation: notebooks-rendered/05_model_validation.ipynb
      - 06 Real robots: notebooks-rendered/06_real_robots.ipynb
  - Reproducibility and speed: reproducibility.md
  - Design: design.md
  - Contracts: CONTRACTS.md
  - Pipeline: PIPELINE.md
  - API:
      - jou_lib.io.setup: api/setup.md
      - jou_lib.workflows: api/workflows.md
      - jou_lib.pipeline: api/pipeline.md
      - jou_lib.studies.bag_survey: api/bag_survey.md
hooks:
  - tools/docs_hooks.py
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
plugins:
  - search
  - mkdocs-jupyter:
      include: ["notebooks-rendered/*.ipynb"]
      execute: false  # the committed outputs of make report, as they are
      include_source: true
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
