# The documentation site: `mkdocs build --strict` (the test suite builds it: tests/test_docs.py).
site_name: mtrmap
site_description: Multi-directional traversability maps for ground robots, learned from physics simulation
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
hooks:
  - docs/hooks.py
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            members_order: source
            show_root_heading: true
            heading_level: 2
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Guide:
      - Start here: guide/index.md
      - Conventions and formats: guide/conventions.md
      - Terrain: guide/terrain.md
      - Simulation and labels: guide/simulation.md
      - Training and the pipeline: guide/training.md
      - Maps as robots see them: guide/sensor_maps.md
      - On the robot: guide/robot.md
      - Planning and driving: guide/planning.md
      - Evaluating on your data: guide/evaluating.md
      - When things go wrong: guide/troubleshooting.md
  - Model card: model_card.md
  - Experiments: experiments/index.md
  - Design: design.md
  - API reference: api.md
  - Changelog: changelog.md
