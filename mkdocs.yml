# MkDocs Material: the docs are Markdown already (and read as they are in the repository), and
# mkdocstrings builds the Python API page by inspecting the compiled module's docstrings.
site_name: raysplit
site_description: Direct volume rendering with controlled precision
repo_url: https://github.com/raysplit/raysplit
docs_dir: docs
site_dir: target/site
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
            allow_inspection: true
            force_inspection: true
            show_source: false
            docstring_style: sphinx
            members_order: source
            filters: ["!^_"]
            show_root_heading: false
validation:
  links:
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.superfences
nav:
  - Home: index.md
  - User guide:
      - Loading data: guide/loading.md
      - Transfer functions: guide/transfer-functions.md
      - Cameras: guide/cameras.md
      - Methods and ε: guide/methods.md
      - Gradients: guide/gradients.md
      - Command line: guide/cli.md
      - Scene format: scene-format.md
      - Viewer: viewer.md
      - Notebook widget: guide/notebook.md
      - napari: guide/napari.md
      - GPU: gpu.md
      - Bricked rendering on Dask: distributed.md
  - Gallery:
      - Real scans: gallery.md
      - TF reconstruction: gallery/tf-fit.md
  - Python API: api.md
  - Internals: internals.md
  - Performance:
      - Evaluation: performance/evaluation.md
      - Tuning history: performance/history.md
      - Benchmark report: bench/report.md
      - Real data: bench/real-data.md
      - Real scans against VTK: bench/real-data-speed.md
      - Certified output: bench/certified.md
      - Viewer latency: bench/viewer.md
      - GPU on lavapipe: bench/gpu-lavapipe/gpu-bench.md
      - Restructuring check: bench/structure.md
      - Bricked rendering: bench/bricked.md
      - Gradients: bench/gradients.md
      - Evaluation report: eval/report.md
