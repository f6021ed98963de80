"""existence_miss = "detection": the existence penalty derived from the log's detection probability."""

from __future__ import annotations

import numpy as np
import pytest

from datasets.errors import ConfigError
from fastslam import FastSLAM2
from fastslam.core import existence_miss


def test_the_rule_is_half_the_break_even_penalty():
    assert existence_miss("detection", 0.1) == pytest.approx(0.1 / 1.8)
    assert existence_miss("detection", 0.5) == pytest.approx(0.5)
    assert existence_miss("detection", 0.9) == 1.0 and existence_miss("detection", 1.0) == 1.0
    assert existence_miss(0.25, 0.1) == 0.25
    # a real landmark gains on average, half of what it would without any penalty
    pd = 0.07
    m = existence_miss("detection", pd)
    assert pd - (1 - pd) * m == pytest.approx(pd / 2)


def test_config_accepts_detection_and_refuses_other_words():
    FastSLAM2(n_particles=3, association="ml", existence_miss="detection")
    with pytest.raises(ConfigError, match="existence_miss"):
        FastSLAM2(n_particles=3, association="ml", existence_miss="often")


def test_runs_on_a_log_with_low_detection_probability(log_small):
    log = log_small.replace(header={**log_small.header, "detection_probability": 0.2})
    est = FastSLAM2(n_particles=5, association="ml", existence_miss="detection").run(log, np.random.default_rng(3))
    assert np.all(np.isfinite(est.pose_mean))
