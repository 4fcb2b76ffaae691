site_name: KITE suite
site_description: A Gymnasium benchmark for zero-shot cross-embodiment manipulation
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            show_source: false
            docstring_style: google
            members_order: source
nav:
  - Overview: index.md
  - Installation: installation.md
  - Environments: environments.md
  - Embodiments: embodiments.md
  - The KITE method: kite.md
  - Baselines: baselines.md
  - Evaluation protocol: evaluation.md
  - Leaderboard: leaderboard.md
  - Tutorials:
      - An episode, demonstrations, your own robot: tutorial.md
      - Runnable tutorial scripts: tutorials.md
  - Benchmarks: benchmarks.md
  - API reference: api.md
exclude_docs: |
  bench/
  tutorials/*.py
not_in_nav: |
  /bench/*
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
