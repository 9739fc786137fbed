site_name: prefcvae
site_description: >-
  A closed-loop planning testbed for controllable trajectory prediction: beta-AgentFormer with the
  PrefCVAE preference loss, a CasADi MPC planner, highway-env and SUMO scenarios, and benchmarks.
docs_dir: docs
site_dir: build/site
strict: true

exclude_docs: |
  gen/
  hooks.py
  benchmarks/

validation:
  omitted_files: warn
  absolute_links: info
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - navigation.footer
    - toc.follow
    - search.highlight
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo
      accent: indigo

hooks:
  - docs/hooks.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            extensions:
              - docs/gen/griffe_rst.py:RstDocstrings
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.arithmatex:
      generic: true

extra_css:
  - stylesheets/extra.css

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts:
      - concepts/index.md
      - The predictor and its latent: concepts/predictor.md
      - Sampling modes: concepts/modes.md
      - Scenarios and events: concepts/scenarios.md
      - The planner: concepts/planner.md
      - At-fault collisions: concepts/collisions.md
      - Metrics: concepts/metrics.md
      - Event branches and the study: concepts/branches.md
  - How-to guides:
      - how-to/index.md
      - Train on your own nuScenes copy: how-to/train-nuscenes.md
      - Add a scenario: how-to/add-scenario.md
      - Plug in your own agent: how-to/own-agent.md
      - Run the study: how-to/run-study.md
      - Run the study on a Ray cluster: how-to/ray-cluster.md
      - Read the results files: how-to/results-files.md
  - Reference:
      - reference/index.md
      - Command line: reference/cli.md
      - Gym environments: reference/gym-envs.md
      - Planner configuration: reference/planner-config.md
      - Scenario options: reference/scenario-options.md
      - API:
          - reference/api/index.md
          - predictor.api: reference/api/predictor-api.md
          - predictor.prefcvae: reference/api/prefcvae.md
          - planner: reference/api/planner.md
          - sim: reference/api/sim.md
          - benchmarks.engine.agents: reference/api/agents.md
          - benchmarks.engine.episode: reference/api/episode.md
          - benchmarks.metrics: reference/api/metrics.md
          - benchmarks.study.stats: reference/api/stats.md
  - Results: results/index.md
  - Design notes: design-notes.md
