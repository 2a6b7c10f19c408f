site_name: oisac
site_description: >-
  Optical integrated sensing and communication for leader-follower robots
  (after Wang & Chen, arXiv:2306.10584).
docs_dir: docs
site_dir: build/site
strict: true
hooks:
  - docs/_ext/readme_include.py  # pages take their text from README.md
exclude_docs: |
  /_ext/

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - admonition
  - tables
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
          paths: [src]
          options:
            docstring_style: google
            extensions:
              - docs/_ext/sphinx_roles.py
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            line_length: 100

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The link design: link.md
  - Screen layouts: layouts.md
  - The follower: follower.md
  - Running on robots: robots.md
  - Experiments against the paper: experiments.md
  - Sweeps on a cluster: sweeps.md
  - Security: security.md
  - API reference:
      - api/index.md
      - Screen link: api/link.md
      - Sensing: api/sensing.md
      - Estimation: api/estimation.md
      - Control: api/control.md
      - Simulation: api/sim.md
      - Experiments: api/experiments.md
      - Logs: api/logs.md
