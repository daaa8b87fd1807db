site_name: vlab
site_description: A virtual biphasic indentation laboratory
docs_dir: docs
strict: true
exclude_docs: |
  hooks.py
nav:
  - Getting started: index.md
  - Guides:
      - A virtual experiment: guides/virtual_experiment.md
      - Calibrate (your own traces too): guides/calibrate.md
      - The study: guides/study.md
      - Reports: guides/report.md
      - Sweeps: guides/sweep.md
      - Benchmarks: guides/bench.md
  - Reference:
      - Python API: reference/api.md
      - Scene files: reference/scenes.md
      - Measurement files: reference/measurements.md
  - Theory:
      - theory/index.md
      - theory/analytic.md
      - theory/stabilisation.md
      - theory/contact.md
      - theory/instruments.md
      - theory/viscoelastic.md
      - theory/sensitivities.md
      - theory/characterisation.md
      - theory/accuracy.md
      - theory/selection.md
hooks:
  - docs/hooks.py
markdown_extensions:
  - tables
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            merge_init_into_class: true
