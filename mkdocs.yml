site_name: skyroute
site_description: Risk-aware routes for a ground robot from one occluded drone photo
docs_dir: docs
theme:
  name: mkdocs
  # no highlight.js from a CDN: the built site loads nothing from the network
  highlightjs: false
strict: true
nav:
  - Home: index.md
  - What was measured: results.md
  - Guide:
      - From photo to route: pipeline.md
      - The viewer: viewer.md
      - Perception: perception.md
      - Occlusion: occlusion.md
      - Planning: planning.md
      - The synthetic city: world.md
      - Experiments: experiments.md
      - Interfaces: interfaces.md
  - Result tables:
      - Routes, test: results/perceptions-test.md
      - Routes, validation: results/perceptions-val.md
      - Drives, test: results/drive-test.md
      - Drives, validation: results/drive-val.md
      - Hidden-ground diagnosis: results/hidden-diagnosis-val.md
  - API:
      - skyroute.pipeline: api/pipeline.md
      - skyroute.perception: api/perception.md
      - skyroute.occlusion: api/occlusion.md
      - skyroute.planning: api/planning.md
      - skyroute.world: api/world.md
      - skyroute.datasets: api/datasets.md
      - skyroute.training: api/training.md
      - skyroute.io: api/io.md
      - skyroute.tiled: api/tiled.md
      - skyroute.experiments: api/experiments.md
      - skyroute.web: api/web.md
      - skyroute.viz: api/viz.md
      - Core modules: api/core.md
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            show_submodules: false
validation:
  # a link to a heading that is not there fails the strict build too
  anchors: warn
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
