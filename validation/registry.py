"""The estimator registry: name -> config class (a frozen dataclass with ``run(log, rng)``).

Three ways to name an estimator, accepted wherever a name is (``run``, a sweep file's
``[[estimators]] name``):

* a built-in name (:data:`ESTIMATORS`);
* a plugin's name: an installed package declares ``name = "module:Class"`` in the entry-point group
  ``fastslam_bench.estimators`` (:data:`ENTRY_POINT_GROUP`);
* a ``module:Class`` spec, importable from the environment (or the working directory).

The contract (docs/plugins.md): the class is a frozen dataclass whose fields are its configuration
(hashed, with its name, into the config hash that keys its random stream) and ``run(log, rng)``
returns a :class:`datasets.Estimate`. Classes are imported lazily, so a broken or missing estimator
package, or a broken plugin, only affects its own entries (one line naming it). The names are part of
the interface (sweep files, the command line, result tables).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import re
import sys

# datasets is imported inside the functions: the command line reads ESTIMATORS to build its --help,
# which must not pay for numpy (benchmarks/bench_cli_startup.py)

ESTIMATORS: dict[str, str] = {
    "fastslam1": "fastslam:FastSLAM1",
    "fastslam2": "fastslam:FastSLAM2",
    "ekf": "baselines:EKFSLAM",
    "smoother": "baselines:Smoother",
    "isam2": "baselines:ISAM2Smoother",
    "deadreckoning": "baselines.dead_reckoning:DeadReckoning",
    "external": "validation.external:External",
}
ENTRY_POINT_GROUP = "fastslam_bench.estimators"
_SPEC = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")


def plugins() -> dict[str, str]:
    """name -> "module:Class" of every installed plugin (entry points; a built-in name is not overridden)."""
    from importlib import metadata

    out = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in ESTIMATORS:
            out.setdefault(ep.name, ep.value)
    return out


def is_spec(name: str) -> bool:
    """Whether ``name`` is a ``module:Class`` spec."""
    return bool(_SPEC.match(name))


def known() -> dict[str, str]:
    """Every estimator by name: the built-ins, then the plugins."""
    return {**ESTIMATORS, **plugins()}


def estimator_class(name: str):
    """The config class of ``name`` (a built-in, a plugin, or ``module:Class``); ConfigError if none."""
    from datasets.errors import ConfigError

    target = ESTIMATORS.get(name) or plugins().get(name) or (name if is_spec(name) else None)
    if target is None:
        raise ConfigError(f"unknown estimator {name!r} (known: {', '.join(known())}; or module:Class)",
                          field="estimator")
    module, cls = target.split(":")
    if "" not in sys.path and is_spec(name):  # a spec may name a module of the working directory
        sys.path.append("")
    try:
        found = getattr(importlib.import_module(module), cls)
    except Exception as e:  # noqa: BLE001 - a broken plugin affects only its own entries
        raise ConfigError(f"estimator {name!r} ({target}) is not available: {type(e).__name__}: "
                          f"{str(e).splitlines()[0] if str(e) else ''}".rstrip(": "), field="estimator") from None
    if not (isinstance(found, type) and dataclasses.is_dataclass(found) and callable(getattr(found, "run", None))):
        raise ConfigError(f"estimator {name!r} ({target}) is not a dataclass with run(log, rng)", field="estimator")
    return found


def fields(name: str) -> dict:
    """The configuration fields of estimator ``name`` and their defaults (None where a field has none)."""
    out = {}
    for f in dataclasses.fields(estimator_class(name)):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
        else:
            out[f.name] = None
    return out


def make_estimator(name: str, params: dict | None = None):
    """Instantiate estimator ``name`` with ``params`` (unknown parameters refused, named)."""
    from datasets.errors import ConfigError

    cls = estimator_class(name)
    params = dict(params or {})
    known_fields = {f.name for f in dataclasses.fields(cls)}
    for key in params:
        if key not in known_fields:
            raise ConfigError(f"unknown parameter {key!r} for estimator {name!r} (known: "
                              f"{', '.join(sorted(known_fields))})", field=f"estimators.{name}.{key}")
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
