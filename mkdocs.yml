site_name: quadsim-jax
site_description: QuadSim's quadcopter attitude dynamics as a pure-functional, vmappable JAX environment
theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections
nav:
  - Home: index.md
  - The environment: environment.md
  - Training: training.md
  - Run folders: run-folders.md
  - Comparison and the study: study.md
  - Adapters: adapters.md
  - To the bench: deploy.md
  - Speed: speed.md
  - The paper and the original code: paper.md
  - API reference: reference.md
hooks:
  - docs/hooks.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
