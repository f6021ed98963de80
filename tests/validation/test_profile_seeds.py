"""The nightly, claims-map and claims-corners profiles share no log with ci: their log seeds (from the plan, without
simulating) are disjoint from ci's, and the first nominal log of each, simulated, has another digest
than ci's; with ci's root seed the same trial gives ci's log bit for bit (the check would see it)."""

from __future__ import annotations

import dataclasses
import tomllib

import pytest

from validation.profiles import load_profile, profile_path
from validation.sweep import parse_sweep, plan
from validation.sweep.plan import log_seed
from validation.sweep.tasks import LogJob, make_log_task

DISJOINT_FROM_CI = ("nightly", "claims-map", "claims-corners")


def _profile(name):
    """The profile; a ``courses`` axis is cut to its first course (which needs no external data: its
    trials, indices and seeds are the one-course sweep's)."""
    doc = tomllib.loads(profile_path(name).read_text())
    if "courses" in doc:
        doc["course"] = doc.pop("courses")[0]
    return parse_sweep(doc)


def _log_seeds(cfg) -> set:
    trials, _ = plan(cfg)
    return {(s["root"], tuple(s["spawn_key"])) for s in (log_seed(cfg.root_seed, t.index) for t in trials)}


@pytest.mark.parametrize("name", DISJOINT_FROM_CI)
def test_log_seeds_are_disjoint_from_ci(name):
    ci, cfg = load_profile("ci"), _profile(name)
    assert cfg.root_seed != ci.root_seed
    assert not _log_seeds(cfg) & _log_seeds(ci)


def test_the_disjoint_profiles_have_distinct_roots():
    roots = {n: _profile(n).root_seed for n in ("ci", *DISJOINT_FROM_CI, "association")}
    assert len(set(roots.values())) == len(roots), roots


def _first_nominal_digest(cfg, tmp_path) -> str:
    trials, _ = plan(cfg)
    t = next(t for t in trials if t.regime == "nominal" and t.seed_index == 0)
    path = tmp_path / f"{cfg.name}-{cfg.root_seed}.npz"
    make_log_task(LogJob(t.log_id, str(path), cfg.source_kind.log_job(cfg, t)))
    return path.with_suffix(".sha256").read_text().strip()


def test_simulated_logs_differ_from_ci_and_would_not_with_its_root(tmp_path):
    ci = load_profile("ci")
    ci_digest = _first_nominal_digest(ci, tmp_path)
    for name in DISJOINT_FROM_CI:
        cfg = _profile(name)
        assert _first_nominal_digest(cfg, tmp_path) != ci_digest, name
    same_root = dataclasses.replace(_profile("nightly"), root_seed=ci.root_seed)  # the old shared root
    assert _first_nominal_digest(same_root, tmp_path) == ci_digest
