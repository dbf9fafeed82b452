site_name: taskqp
site_description: Velocity-level task control of redundant robot arms that avoid obstacles, in closed form and by QP.
repo_name: taskqp
strict: true
docs_dir: docs
site_dir: site
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
  palette:
    scheme: default
nav:
  - Getting started: index.md
  - Concepts: concepts.md
  - Tutorials:
      - Compose a stack: tutorials/stack.md
      - Your own robot from a URDF: tutorials/urdf.md
      - Closed form against QP: tutorials/closed-form-vs-qp.md
      - A moving obstacle with the live view: tutorials/moving-obstacle.md
      - A safety campaign: tutorials/campaign.md
  - The paper's equations: equations.md
  - API reference: api.md
  - Benchmark: benchmark.md
  - Changelog: changelog.md
markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            show_root_heading: true
            show_root_full_path: false
            show_source: false
            members_order: source
            docstring_style: sphinx
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
