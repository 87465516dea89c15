site_name: agv-env
site_description: Gymnasium environments of an autonomous ground vehicle, scripted controllers and learned baselines
repo_url: https://github.com/agv-env/agv-env
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    scheme: default
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Environments: environments.md
  - Physics: physics.md
  - Controllers: controllers.md
  - Training: training.md
  - Benchmark: benchmark.md
  - Performance: performance.md
  - Reliability: reliability.md
  - Development: development.md
  - API:
      - agv_env: api/agv_env.md
      - controllers: api/controllers.md
      - train: api/train.md
not_in_nav: |
  /results/**
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
markdown_extensions:
  - attr_list
  - admonition
  - tables
  - toc:
      permalink: true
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
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
