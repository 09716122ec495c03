# The documentation site: `make docs` builds it offline into site/ (`mkdocs build --strict`;
# tests/test_docs.py runs the same build in the suite). No plugin here fetches anything:
# Material's search runs in the browser, fonts are the system's (font: false).
# docs/hooks.py renders the CLI, TOML and per-module API references from the code.
site_name: torquemin
site_description: Torque-optimal redundancy resolution for robot manipulators
docs_dir: docs
site_dir: site
# file:// friendly links (index.html in every URL), so the built site opens from disk
use_directory_urls: false
exclude_docs: |
  *.py
  __pycache__/
strict: true
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
    - search.share
  palette:
    primary: indigo

hooks:
  - docs/hooks.py

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            extensions:
              - docs/griffe_roles.py
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            members_order: source
            heading_level: 2
            filters: ["!^_"]
            show_if_no_docstring: true

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.details
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

nav:
  - Home: index.md
  - Tutorial:
      - Getting started: getting-started.md
  - How-to guides:
      - Real robots: real-robots.md
      - Studies at scale: studies.md
      - Reproducing the report: reproducing.md
  - Explanations:
      - The methods: methods.md
      - Bounded and at rest: bounded.md
      - The whole-motion optimum: optimal.md
      - Speed: speed.md
      - Architecture: architecture.md
  - Reference:
      - Command line: cli.md
      - Scenario and study files: toml.md
      - API:
          - torquemin: api/index.md
          - torquemin.methods: api/methods.md
          - torquemin.robots: api/robots.md
          - torquemin.plants: api/plants.md
          - torquemin.scenarios: api/scenarios.md
          - torquemin.optimal: api/optimal.md
          - torquemin.sweeps: api/sweeps.md
