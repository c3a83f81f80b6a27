# The documentation site: `make docs` (mkdocs build --strict: every warning, e.g. a broken link, is
# an error; CI runs it).  Pages are docs/*.md; the API pages are generated from the docstrings.
site_name: eyehand-casadi
site_description: Eye-hand coordination as belief-space optimal control (Erez et al., AAAI 2011)
repo_name: eyehand-casadi
docs_dir: docs
site_dir: site
strict: true
# the reports' own copies of their tables (eyehand-sweep report --docs); the pages include them
exclude_docs: |
  figures/*.md
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
markdown_extensions:
  - tables
  - admonition
  - attr_list
  - md_in_html
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            heading_level: 2
            members_order: source
            filters: ["!^_"]
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - User guide:
      - Using it: usage.md
      - Config keys: config.md
      - Outputs: outputs.md
      - Comparing solvers: compare.md
      - Closed loop: closed-loop.md
      - Comparing with human trials: data.md
      - Fitting to behaviour: fit.md
      - Sweeps: sweeps.md
      - Code generation: codegen.md
      - Security: security.md
  - The model:
      - How we read the paper: model.md
      - As implemented: implementation.md
  - Results:
      - Behaviour: results/index.md
      - The default scene: results/default-scene.md
      - Is it the optimum?: results/optimality.md
      - The time step: results/time-step.md
      - Refinement to convergence: convergence.md
      - The 12 scenes: results/scenes.md
      - Correlated uncertainty: results/correlated.md
      - Parameter regimes: results/regimes.md
      - Closed loop: results/closed-loop.md
  - Benchmarks: benchmarks.md
  - Development:
      - Contributing: development.md
      - Architecture: architecture.md
  - API reference: api.md
