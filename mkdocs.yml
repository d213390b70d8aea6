# The docs site: `mkdocs serve` to read it locally, `mkdocs build --strict` as CI does
# (a broken link, anchor or API reference fails the build). Install: pip install -e '.[docs]'
site_name: crane-cosim
site_description: >-
  FMI 2.0 Co-Simulation FMUs of a wind-power lattice-boom crawler crane and a turbulent wind
  model, with a co-simulation master, a HIL bench, fault injection, ensembles and calibration
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The command line: cli.md
  - Installing (wheel, caches): install.md
  - The model: model.md
  - The FMUs: fmus.md
  - CraneWind.fmu (coupled): cranewind.md
  - FMU metadata and SSP sets: fmus-metadata.md
  - FMI 3.0 FMUs: fmi3.md
  - Master and scripting: master.md
  - Results and plots: results.md
  - Examples: examples.md
  - Faults: faults.md
  - Checkpoint and resume: checkpoint.md
  - HIL bench and OPC UA: hil.md
  - Browser dashboard: dashboard.md
  - Ensembles: ensembles.md
  - Calibration:
      - calibration.md
      - The paper fit: paper-fit.md
  - Performance: performance.md
  - API reference:
      - api/index.md
      - crane_cosim (run): api/crane_cosim.md
      - crane_cosim.engine: api/engine.md
      - crane_cosim.app: api/app.md
      - crane_cosim.faults: api/faults.md
      - crane_cosim.hil.bridge: api/hil.md
      - crane_cosim_fmi: api/fmi.md
      - crane_fmu and wind_fmu: api/library.md
  - Contributing: contributing.md
  - Changelog: changelog.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - attr_list
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2
