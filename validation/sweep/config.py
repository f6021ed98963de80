"""The sweep file: its schema (every key, its type and range) and parsing into a :class:`SweepConfig`.

The file format is documented in :mod:`validation.sweep`. Unknown keys, bad values, unknown
estimators or regimes: :class:`~datasets.errors.ConfigError` naming the file and the key.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from datasets import REGIMES, is_builtin_course, load_course, make_regime
from datasets.errors import BenchError, ConfigError
from datasets.limits import MAX_PARTICLES, MAX_SEED, MAX_SWEEP_SEEDS, MAX_SWEEP_TASKS, SCALE_RANGE
from datasets.logfile import canonical_json
from datasets.world import REGIME_WORLD, check_clutter
from validation.metrics import DEFAULT_DIVERGENCE_THRESHOLD, DEFAULT_RELATIVE_DIVERGENCE
from validation.registry import ESTIMATORS, config_hash, estimator_config, make_estimator
from validation.sources import MAX_REGIME_BLOCKS, REGIME_BLOCK_STRIDE, SOURCES, Source, SweepRegime
from validation.tomlfields import SAFE_NAME as _SAFE
from validation.tomlfields import check_keys as _check_keys
from validation.tomlfields import err as _err
from validation.tomlfields import find_path as _find_path
from validation.tomlfields import integer as _int
from validation.tomlfields import positive as _pos_float
from validation.tomlfields import string as _str

TOP_KEYS = ("name", "description", "course", "courses", "loops", "seeds", "root_seed", "divergence_threshold",
            "relative_divergence",
            "keep_estimates", "source", "regimes", "estimators")
REGIME_KEYS = ("name", "motion_scale", "sensor_scale", "inflation", "clutter", "detection_probability", "block")
ENTRY_KEYS = ("name", "regimes", "label")
KEEP = ("first", "all", "none")


@dataclass(frozen=True)
class EstimatorSpec:
    """One estimator configuration of the sweep, resolved when the file is parsed: ``estimator`` is the
    configured instance whose ``config`` was hashed, and it is what the worker runs."""

    name: str
    label: str
    params: dict  # as given in the sweep file
    config: dict  # the full configuration (defaults filled in)
    config_hash: str
    regimes: tuple | None  # restriction, or None for all
    estimator: object = field(default=None, compare=False)

    def seed_words(self) -> tuple[int, int]:
        return int(self.config_hash[:8], 16), int(self.config_hash[8:16], 16)


@dataclass(frozen=True)
class SweepConfig:
    name: str
    course: str
    loops: int
    seeds: int
    root_seed: int
    divergence_threshold: float
    keep_estimates: str
    source: dict
    regimes: tuple[SweepRegime, ...]
    estimators: tuple[EstimatorSpec, ...]
    description: str = ""
    path: str | None = None
    text: str | None = None
    course_info: dict = field(default_factory=dict)
    #: k of the relative divergence (judging only: not part of the sweep hash, changes no run)
    relative_divergence: float = DEFAULT_RELATIVE_DIVERGENCE
    #: further courses of a ``courses = [...]`` grid axis after the first (``course``): (spec, info) pairs
    extra_courses: tuple = ()

    def courses(self) -> list[tuple[str, dict]]:
        """(spec, info) of every course of the grid, the first being ``course``."""
        return [(self.course, self.course_info), *self.extra_courses]

    @property
    def kind(self) -> str:
        return self.source["kind"]

    @property
    def source_kind(self) -> Source:
        """The registered entry of this sweep's source kind (:mod:`validation.sources`)."""
        return SOURCES[self.kind]

    def regime_names(self) -> list[str]:
        return self.source_kind.regime_names(self.source, self.regimes)

    def resolved(self) -> dict:
        """The resolved configuration (JSON-able). ``hashed()`` is the part that identifies the sweep."""
        d = self.hashed()
        d["description"] = self.description
        d["path"] = self.path
        d["relative_divergence"] = self.relative_divergence
        d.update(self.source_kind.resolved(self))
        return d

    def hashed(self) -> dict:
        src = {k: v for k, v in self.source.items() if k != "data"}
        d = {
            "name": self.name, "loops": self.loops, "seeds": self.seeds, "root_seed": self.root_seed,
            "divergence_threshold": self.divergence_threshold, "keep_estimates": self.keep_estimates,
            "source": src,
            "estimators": [{"name": e.name, "label": e.label, "config": e.config, "config_hash": e.config_hash,
                            "regimes": list(e.regimes) if e.regimes is not None else None}
                           for e in self.estimators],
        }
        d.update(self.source_kind.hashed(self))
        return d

    @property
    def sweep_hash(self) -> str:
        return hashlib.sha256(canonical_json(self.hashed()).encode()).hexdigest()


def _scale(d, key, path, prefix="", default=None):
    """A regime factor within the documented bounds ``datasets.limits.SCALE_RANGE``."""
    v = _pos_float(d, key, path, prefix, default)
    if not SCALE_RANGE[0] <= v <= SCALE_RANGE[1]:
        raise _err(f"{v!r} outside the documented bounds [{SCALE_RANGE[0]:g}, {SCALE_RANGE[1]:g}] (datasets.limits)",
                   path, prefix + key)
    return v


def _check_size(cfg, path, allow_large: bool) -> None:
    """Up-front limits of a sweep, checked before anything is planned: seeds, tasks (the source's trial
    count x estimator configurations), the source's own (steps per trial), particles; ``allow_large``
    lifts them."""
    if allow_large:
        return
    hint = "(give sweep --allow-large to lift the limit)"

    def fail(msg, fld):
        raise _err(f"{msg} {hint}", path, fld)

    if cfg.seeds > MAX_SWEEP_SEEDS:
        fail(f"{cfg.seeds} seeds is above the limit of {MAX_SWEEP_SEEDS}", "seeds")
    n_tasks = cfg.source_kind.n_trials(cfg) * len(cfg.estimators)
    if n_tasks > MAX_SWEEP_TASKS:
        fail(f"{n_tasks} tasks (trials x estimator configurations) is above the limit of {MAX_SWEEP_TASKS}", "seeds")
    cfg.source_kind.check_size(cfg, fail)
    for e in cfg.estimators:
        n = e.params.get("n_particles")
        if isinstance(n, int) and n > MAX_PARTICLES:
            raise _err(f"{n} particles is above the limit of {MAX_PARTICLES} {hint}", path,
                       f"estimators ({e.label}).n_particles")


def _course_info(spec: str, path) -> dict:
    course = load_course(spec)
    arr = {"landmarks": course.landmarks.tolist(), "waypoints": course.waypoints.tolist(),
           "landmark_ids": course.landmark_ids.tolist(), "start": list(course.start)}
    digest = hashlib.sha256(canonical_json(arr).encode()).hexdigest()
    return {"name": course.name, "builtin": is_builtin_course(spec), "digest": digest}


def _label_token(key, value) -> str:
    if key == "n_particles":
        return f"M{value}"
    if isinstance(value, str):
        return value
    if isinstance(value, float):
        return f"{key}{value:g}"
    return f"{key}{value}"


def _parse_regimes(doc, path) -> tuple[SweepRegime, ...]:
    regs = doc.get("regimes")
    if not isinstance(regs, list) or not regs:
        raise _err("needs at least one [[regimes]] entry", path, "regimes")
    out, seen = [], set()
    for i, r in enumerate(regs):
        pre = f"regimes[{i}]."
        if not isinstance(r, dict):
            raise _err("must be a table", path, f"regimes[{i}]")
        _check_keys(r, REGIME_KEYS, path, pre)
        name = _str(r, "name", path, pre)
        if not _SAFE.match(name):
            raise _err(f"regime name {name!r} may only hold letters, digits and _ . + = -", path, pre + "name")
        if name in seen:
            raise _err(f"duplicate regime {name!r}", path, pre + "name")
        seen.add(name)
        inflation = _scale(r, "inflation", path, pre, 1.0)
        inline = any(k in r for k in ("motion_scale", "sensor_scale", "clutter", "detection_probability"))
        if not inline:
            if name not in REGIMES:
                raise _err(f"unknown regime {name!r} (built-in: {', '.join(REGIMES)}; or give motion_scale / "
                           f"sensor_scale / clutter / detection_probability for an inline regime)", path,
                           pre + "name")
            m, s = REGIMES[name]
            world = REGIME_WORLD.get(name, {})
        else:
            if name in REGIMES:
                raise _err(f"{name!r} is a built-in regime name; give the inline regime another name", path,
                           pre + "name")
            m = _scale(r, "motion_scale", path, pre, 1.0)
            s = _scale(r, "sensor_scale", path, pre, 1.0)
            world = {"clutter": r.get("clutter", 0.0), "detection_probability": r.get("detection_probability", 1.0)}
            try:
                check_clutter(world["clutter"], world["detection_probability"])
            except ConfigError as e:
                raise _err(e.detail, path, pre + e.field) from None
            world = {k: float(v) for k, v in world.items()}
        block = _int(r, "block", path, pre, 0, minimum=0)
        if block >= MAX_REGIME_BLOCKS:
            raise _err(f"must be < {MAX_REGIME_BLOCKS}, got {block}", path, pre + "block")
        if out and block < out[-1].block:
            raise _err(f"blocks must not decrease down the list (the previous regime's is {out[-1].block})",
                       path, pre + "block")
        out.append(SweepRegime(make_regime(m, s, inflation, name=name, **world), block))
    return tuple(out)


def _parse_estimators(doc, path, regime_names) -> tuple[EstimatorSpec, ...]:
    ents = doc.get("estimators")
    if not isinstance(ents, list) or not ents:
        raise _err("needs at least one [[estimators]] entry", path, "estimators")
    out, labels = [], {}
    for i, e in enumerate(ents):
        pre = f"estimators[{i}]."
        if not isinstance(e, dict):
            raise _err("must be a table", path, f"estimators[{i}]")
        name = _str(e, "name", path, pre)
        if name not in ESTIMATORS:
            raise _err(f"unknown estimator {name!r} (known: {', '.join(ESTIMATORS)})", path, pre + "name")
        only = e.get("regimes")
        if only is not None:
            if not isinstance(only, list) or not only or not all(isinstance(x, str) for x in only):
                raise _err("must be a non-empty list of regime names", path, pre + "regimes")
            for x in only:
                if x not in regime_names:
                    raise _err(f"unknown regime {x!r} (this sweep's: {', '.join(regime_names)})", path,
                               pre + "regimes")
            only = tuple(x for x in regime_names if x in only)
        prefix = e.get("label", name)
        if not isinstance(prefix, str) or not prefix or not _SAFE.match(prefix):
            raise _err(f"label must be a non-empty string of letters, digits and _ . + = -, got {prefix!r}", path,
                       pre + "label")
        params = {k: v for k, v in e.items() if k not in ENTRY_KEYS}
        axes = [(k, v) for k, v in params.items() if isinstance(v, list)]
        for k, v in axes:
            if not v:
                raise _err("an empty grid axis", path, pre + k)
        fixed = {k: v for k, v in params.items() if not isinstance(v, list)}
        for combo in itertools.product(*[v for _, v in axes]) if axes else [()]:
            p = {**fixed, **{k: c for (k, _), c in zip(axes, combo, strict=True)}}
            try:
                est = make_estimator(name, p)
            except ConfigError as err:
                bad = err.field.split(".")[-1] if err.field and err.field.count(".") >= 2 else None
                raise _err(err.detail, path, pre + bad if bad else f"estimators[{i}]") from None
            cfg = estimator_config(est)
            tokens = [prefix]
            if "n_particles" in p:
                tokens.append(_label_token("n_particles", p["n_particles"]))
            tokens += [_label_token(k, p[k]) for k, _ in axes if k != "n_particles"]
            label = "-".join(str(t) for t in tokens)
            if not _SAFE.match(label):
                raise _err(f"label {label!r} would not be a safe file name; give a label", path, pre + "label")
            if label in labels:
                raise _err(f"label {label!r} is already used by estimators[{labels[label]}]; give a distinct label",
                           path, pre + "label")
            labels[label] = i
            plain = _plain_cfg(cfg)
            out.append(EstimatorSpec(name, label, p, plain, config_hash(name, plain), only, est))
    return tuple(out)


def _plain_cfg(cfg: dict) -> dict:
    return json.loads(json.dumps(cfg, default=lambda o: o.item() if hasattr(o, "item") else str(o)))


def parse_sweep(doc: dict, path=None, text: str | None = None, course: str | None = None,
                data: str | None = None, allow_large: bool = False) -> SweepConfig:
    """Validate a parsed sweep document and resolve it (CLI overrides ``course`` and ``data``).
    The size limits of :func:`_check_size` apply unless ``allow_large``."""
    if not isinstance(doc, dict):
        raise _err("top level must be a table", path, None)
    _check_keys(doc, TOP_KEYS, path)
    base = Path(path).resolve().parent if path else None
    name = _str(doc, "name", path, default=Path(path).stem if path else "sweep")
    if not _SAFE.match(name):
        raise _err(f"sweep name {name!r} may only hold letters, digits and _ . + = -", path, "name")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise _err("must be a string", path, "description")
    loops = _int(doc, "loops", path, default=1, minimum=1)
    seeds = _int(doc, "seeds", path, default=1, minimum=1)
    root_seed = _int(doc, "root_seed", path, default=0, minimum=0)
    if root_seed > MAX_SEED:
        raise _err(f"must be at most 2^63 - 1, got {root_seed}", path, "root_seed")
    thr = _pos_float(doc, "divergence_threshold", path, default=DEFAULT_DIVERGENCE_THRESHOLD)
    rel_k = _pos_float(doc, "relative_divergence", path, default=DEFAULT_RELATIVE_DIVERGENCE)
    keep = doc.get("keep_estimates", "first")
    if keep not in KEEP:
        raise _err(f"must be one of {', '.join(KEEP)}, got {keep!r}", path, "keep_estimates")

    src = doc.get("source", {"kind": "simulated"})
    if not isinstance(src, dict):
        raise _err("must be a table", path, "source")
    kind = src.get("kind", "simulated")
    if kind not in SOURCES:
        raise _err(f"unknown source kind {kind!r} (known: {', '.join(SOURCES)})", path, "source.kind")
    entry = SOURCES[kind]
    _check_keys(src, entry.keys, path, "source.")
    specs = doc.get("courses")
    if specs is not None:
        if "course" in doc:
            raise _err("give course or courses, not both", path, "courses")
        if (not isinstance(specs, list) or not specs or not all(isinstance(c, str) and c for c in specs)
                or len(set(specs)) != len(specs)):
            raise _err(f"must be a non-empty list of distinct course names or files, got {specs!r}", path, "courses")
        if course:  # the CLI override replaces the whole axis
            specs = [course]
    else:
        specs = [course or doc.get("course", "default")]
    course_spec = specs[0]
    if not isinstance(course_spec, str) or not course_spec:
        raise _err(f"must be a course name or file, got {course_spec!r}", path, "course")
    if not _is_builtin(course_spec):
        course_spec = _find_path(course_spec, None if course else base)
    extra_specs = [c if _is_builtin(c) else _find_path(c, base) for c in specs[1:]]
    extra_courses = ()
    course_info = {}
    regimes = ()
    if entry.no_regimes is not None and "regimes" in doc:
        raise _err(entry.no_regimes, path, "regimes")
    source = entry.parse(src, path, base, data)
    if entry.no_regimes is None:  # the source simulates its regimes on the sweep's courses
        try:
            course_info = _course_info(course_spec, path)
            extra_courses = tuple((c, _course_info(c, path)) for c in extra_specs)
        except BenchError as e:
            raise _err(f"cannot load course: {e}", path, "courses" if specs[1:] else "course") from None
        names = [course_info["name"], *(i["name"] for _, i in extra_courses)]
        if len(set(names)) != len(names):
            raise _err(f"two courses share a name ({', '.join(names)})", path, "courses")
        regimes = _parse_regimes(doc, path)
        sizes = [sum(r.block == b for r in regimes) for b in sorted({r.block for r in regimes})]
        if len(sizes) > 1 and seeds * max(sizes) > REGIME_BLOCK_STRIDE:
            raise _err(f"{seeds} seeds x {max(sizes)} regimes is above the {REGIME_BLOCK_STRIDE} trials a regime "
                       f"block holds", path, "seeds")
    regime_names = entry.regime_names(source, regimes)
    if not allow_large and seeds > MAX_SWEEP_SEEDS:  # before the estimator grid is expanded
        raise _err(f"{seeds} seeds is above the limit of {MAX_SWEEP_SEEDS} (give sweep --allow-large to lift the "
                   "limit)", path, "seeds")
    estimators = _parse_estimators(doc, path, regime_names)
    cfg = SweepConfig(name, course_spec, loops, seeds, root_seed, thr, keep, source, regimes, estimators,
                      description, None if path is None else str(path), text, course_info, rel_k, extra_courses)
    _check_size(cfg, path, allow_large)
    return cfg


def _is_builtin(spec: str) -> bool:
    return is_builtin_course(spec)


def load_sweep(path, course: str | None = None, data: str | None = None, allow_large: bool = False) -> SweepConfig:
    """Read and validate a sweep TOML file (ConfigError names the file and the key)."""
    from datasets.files import read_input_text
    from datasets.limits import MAX_TEXT_INPUT_BYTES

    path = Path(path)
    text = read_input_text(path, limit=MAX_TEXT_INPUT_BYTES, error_cls=ConfigError, what="sweep file")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise _err(f"not valid TOML: {e}", path, None) from None
    except RecursionError:
        raise _err("not valid TOML (nested too deeply)", path, None) from None
    return parse_sweep(doc, path, text, course, data, allow_large)
