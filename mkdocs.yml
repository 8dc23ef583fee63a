# The documentation site: `mkdocs build --strict` (or `mkdocs serve`) from the
# repository root, with the docs extra installed (pip install -e ".[docs]").
# docs/_hooks.py generates the API pages (one per public module), the CLI
# reference (from jaxrt.cli.build_parser) and the course pages (the notebooks
# in notebooks/, executed copies from build/notebooks/ where the test suite
# left them), and fills the "API reference" and "Course" sections below.
site_name: jaxrt
site_description: A functional raytracer in JAX that reproduces a course report on raytracing the Cornell box
docs_dir: docs
site_dir: build/site
strict: true
exclude_docs: |
  _hooks.py
  gallery.py
  *.pyc
not_in_nav: |
  /gallery/*.png

theme:
  name: material
  features:
    - navigation.tabs
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - content.code.copy
    - search.suggest
  palette:
    - scheme: default
      primary: indigo
      toggle: {icon: material/brightness-7, name: dark mode}
    - scheme: slate
      primary: indigo
      toggle: {icon: material/brightness-4, name: light mode}

hooks:
  - docs/_hooks.py

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            members_order: source
            filters: ["!^_"]
            show_submodules: true
            merge_init_into_class: true
            docstring_section_style: table
  - mkdocs-jupyter:
      execute: false
      include_source: true
      ignore_h1_titles: false
      include_requirejs: true
      cache_dir: build/mkdocs-jupyter-cache

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc: {permalink: true}
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight: {anchor_linenums: false}
  - pymdownx.inlinehilite
  - pymdownx.arithmatex: {generic: true}

extra_css:
  - stylesheets/extra.css

extra_javascript:
  - javascripts/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js

nav:
  - Home: index.md
  - Course:
      - course/index.md
  - How-to:
      - howto/index.md
      - howto/render-a-preset.md
      - howto/your-own-scene.md
      - howto/extend.md
      - howto/load-a-mesh.md
      - scene-files.md
      - howto/devices.md
      - distributed.md
      - howto/mitsuba.md
      - howto/benchmarks.md
      - Gallery: gallery.md
  - Explanation:
      - architecture.md
      - conventions.md
      - scenes.md
      - materials.md
      - cornell-box.md
      - report-notes.md
      - antialiasing.md
      - gradients.md
      - flare-and-water.md
      - path-tracing.md
      - photon-mapping.md
      - reliability.md
      - notebooks.md
  - Measurements:
      - benchmarks.md
      - performance.md
      - peers.md
  - API reference:
      - api/index.md
      - cli.md
