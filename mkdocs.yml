site_name: fastslam-bench
site_description: Validation and benchmarking suite for FastSLAM 1.0 / 2.0 against EKF-SLAM and GTSAM smoothing
repo_name: fastslam-bench
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            show_submodules: true
            show_source: false
            docstring_style: google
            show_root_heading: true
            show_if_no_docstring: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2
markdown_extensions:
  - tables
  - admonition
  - attr_list
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The world and the log: world.md
  - Estimators: estimators.md
  - Sweeps and profiles: sweeps.md
  - Reading the report: report.md
  - The gate in CI: ci.md
  - Gate statistics: gate.md
  - Real data: data.md
  - Real data, calibrated: realdata.md
  - Validating your own estimator: plugins.md
  - Hostile input and faults: hostile.md
  - What the suite finds: findings.md
  - Speed: speed.md
  - Measurements: measurements.md
  - Architecture: architecture.md
  - API reference:
      - datasets: api/datasets.md
      - fastslam: api/fastslam.md
      - baselines: api/baselines.md
      - validation: api/validation.md
