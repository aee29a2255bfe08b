# The manual: `make docs` builds it (mkdocs build --strict) into the git-ignored out/site/.
site_name: mount-env
site_description: Engine-mount design as a physics model, a Gymnasium environment and a
  black-box-optimisation benchmark
docs_dir: docs
site_dir: out/site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The model: model.md
  - Engines: engines.md
  - Problems: problems.md
  - Optimisers: optimizers.md
  - Environments and RL: environments.md
  - Benchmarks: benchmarks.md
  - Performance: performance.md
  - Guarantees: guarantees.md
  - API reference: reference.md
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
hooks:
  - tools/docs_hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_root_heading: true
            show_source: false
            members_order: source
            show_if_no_docstring: false
            filters: ["!^_"]
validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
