"""An example fastslam-bench plugin: one estimator, declared in pyproject.toml's entry points."""
