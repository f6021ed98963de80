"""Shared fixtures: small courses and logs made by the project's own code (no third-party data)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from datasets import Course, default_course, get_regime, make_regime, simulate

SHARED = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
WEBMAP = SHARED / "courses" / "bailey_webmap.json"
MRCLAM6 = SHARED / "mrclam" / "MRCLAM_Dataset6"


REQUIRE_DATA_ENV = "FASTSLAM_BENCH_REQUIRE_DATA"


def require_data() -> bool:
    """Whether a missing external dataset fails the tests that need it (``FASTSLAM_BENCH_REQUIRE_DATA=1``)."""
    return os.environ.get(REQUIRE_DATA_ENV, "").strip() not in ("", "0")


DATA_FIXTURES = ("webmap_path",)  # fixtures that read external data: their tests are needs_data


def pytest_collection_modifyitems(config, items):
    for item in items:
        if any(f in getattr(item, "fixturenames", ()) for f in DATA_FIXTURES):
            item.add_marker(pytest.mark.needs_data)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """A ``needs_data`` test that skips (its dataset is missing) fails instead when data are required:
    a CI that provides the data must never skip these tests silently."""
    outcome = yield
    rep = outcome.get_result()
    if rep.skipped and require_data() and item.get_closest_marker("needs_data") is not None:
        reason = rep.longrepr[2] if isinstance(rep.longrepr, tuple) else str(rep.longrepr)
        rep.outcome = "failed"
        rep.longrepr = f"{REQUIRE_DATA_ENV}=1 and a needs_data test skipped: {reason}"


def small_course() -> Course:
    """A 60 m x 40 m loop with 12 landmarks: quick to simulate, every landmark seen several times."""
    wp = np.array([[30.0, -2.0], [55.0, 5.0], [58.0, 30.0], [35.0, 40.0], [5.0, 38.0], [-8.0, 18.0]])
    lm = np.array([
        [10.0, -8.0], [25.0, 6.0], [45.0, -6.0], [62.0, 12.0], [50.0, 22.0], [64.0, 36.0],
        [40.0, 47.0], [30.0, 30.0], [10.0, 45.0], [2.0, 28.0], [-14.0, 10.0], [-3.0, 5.0],
    ])
    return Course(name="small_test", landmarks=lm, waypoints=wp, landmark_ids=np.arange(100, 112))


def noise_free_regime(scale: float = 1e-4):
    """All sigmas tiny (x scale of nominal) and told truthfully to the estimators."""
    return make_regime(motion_scale=scale, sensor_scale=scale, name="noise_free")


@pytest.fixture(scope="session")
def course_small():
    return small_course()


@pytest.fixture(scope="session")
def log_small():
    """Nominal noise, one loop of the small course (~1900 steps)."""
    return simulate(small_course(), get_regime("nominal"), loops=1, rng=np.random.default_rng(11), seed=11)


@pytest.fixture(scope="session")
def log_small_noise_free():
    return simulate(small_course(), noise_free_regime(), loops=1, rng=np.random.default_rng(12), seed=12)


@pytest.fixture(scope="session")
def log_default():
    """Nominal noise, one loop of the default course (~10 000 steps)."""
    return simulate(default_course(), get_regime("nominal"), loops=1, rng=np.random.default_rng(13), seed=13)


@pytest.fixture(scope="session")
def webmap_path():
    if not WEBMAP.exists():
        pytest.skip(f"shared data not found at {WEBMAP}")
    return WEBMAP


@pytest.fixture(scope="session")
def tools():
    """The helper functions above, for tests that build their own logs (import mode is importlib, so
    test modules cannot import this file by name)."""

    class _Tools:
        small_course = staticmethod(small_course)
        noise_free_regime = staticmethod(noise_free_regime)
        WEBMAP = WEBMAP
        MRCLAM6 = MRCLAM6

    return _Tools
