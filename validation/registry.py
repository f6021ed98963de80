"""The estimator registry: name -> config class (a frozen dataclass with ``run(log, rng)``).

Classes are imported lazily so that a broken or missing estimator package only affects its own
entries. The names are part of the interface (sweep files, the command line, result tables).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib

# datasets is imported inside the functions: the command line reads ESTIMATORS to build its --help,
# which must not pay for numpy (benchmarks/bench_cli_startup.py)

ESTIMATORS: dict[str, str] = {
    "fastslam1": "fastslam:FastSLAM1",
    "fastslam2": "fastslam:FastSLAM2",
    "ekf": "baselines:EKFSLAM",
    "smoother": "baselines:Smoother",
    "isam2": "baselines:ISAM2Smoother",
    "deadreckoning": "baselines.dead_reckoning:DeadReckoning",
}


def estimator_class(name: str):
    from datasets.errors import ConfigError

    if name not in ESTIMATORS:
        raise ConfigError(f"unknown estimator {name!r} (known: {', '.join(ESTIMATORS)})", field="estimator")
    module, cls = ESTIMATORS[name].split(":")
    try:
        return getattr(importlib.import_module(module), cls)
    except (ImportError, AttributeError) as e:
        raise ConfigError(f"estimator {name!r} is not available in this build ({e})", field="estimator") from None


def make_estimator(name: str, params: dict | None = None):
    """Instantiate estimator ``name`` with ``params`` (unknown parameters refused, named)."""
    from datasets.errors import ConfigError

    cls = estimator_class(name)
    params = dict(params or {})
    fields = {f.name for f in dataclasses.fields(cls)}
    for key in params:
        if key not in fields:
            raise ConfigError(f"unknown parameter {key!r} for estimator {name!r} (known: {', '.join(sorted(fields))})",
                              field=f"estimators.{name}.{key}")
    try:
        return cls(**params)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"bad parameters for estimator {name!r}: {e}", field=f"estimators.{name}") from None


def estimator_config(est) -> dict:
    """The configuration that identifies ``est`` (and keys its random stream): the dataclass's fields,
    without the association-only ones when association is "known" (:func:`datasets.config_dict`)."""
    from datasets.estimate import config_dict

    return config_dict(est)


def config_hash(name: str, config: dict) -> str:
    """Stable hex digest of an estimator's name and configuration (independent of dict order)."""
    from datasets.logfile import canonical_json

    return hashlib.sha256(canonical_json({"estimator": name, "config": config}).encode()).hexdigest()
