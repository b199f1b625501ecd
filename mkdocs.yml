# The user docs and the API reference: `pip install -e ".[docs]" && mkdocs build --strict`
# (CI builds them so; `mkdocs serve` to read them locally).
site_name: cidjax
site_description: CID planning (intent- and style-aware POMDP, IS-DESPOT) for adversarial urban driving, in JAX
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            # Types come from the signatures; a docstring need not repeat them.
            docstring_options:
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
nav:
  - Home: index.md
  - Guide:
      - Architecture: architecture.md
      - World: world.md
      - Rendering: world-render.md
      - IS-DESPOT solver: despot.md
      - Inference: inference.md
      - CID planner: cid.md
      - Baselines: baselines.md
      - Evaluation: evaluation.md
      - highway-env and gymnasium: highway-env.md
      - SUMO: sumo.md
      - Reliability: reliability.md
      - Errors: errors.md
  - API reference:
      - Interface and planning: api/planning.md
      - World: api/world.md
      - IS-DESPOT: api/despot.md
      - Inference: api/inference.md
      - CID: api/cid.md
      - Baselines: api/baselines.md
      - Evaluation: api/evaluation.md
      - Road, trajectories, geometry: api/road.md
      - SUMO world: api/sumo.md
