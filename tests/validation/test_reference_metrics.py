"""``metrics --reference``: the same keys against a reference estimate, plus NIS consistency."""

from __future__ import annotations

import json

import numpy as np
import pytest

from baselines.ekf_slam import EKFSLAM
from datasets import Estimate, save_estimate, save_log
from datasets.errors import EstimateFormatError
from validation.cli import main
from validation.metrics import CLI_KEYS, cli_metrics, nis_consistency, reference_metrics


def truth_as_estimate(log, est) -> Estimate:
    """An estimate that is the truth itself at the estimate's epochs (zero covariances)."""
    K, L = len(est.epochs), len(log.landmark_ids)
    return Estimate(estimator="truth", config={}, log_sha256=log.sha256, epochs=np.asarray(est.epochs),
                    pose_mean=log.true_poses[est.epochs], pose_cov=np.zeros((K, 3, 3)),
                    landmark_ids=log.landmark_ids.copy(), landmark_mean=log.landmarks.copy(),
                    landmark_cov=np.zeros((L, 2, 2)), ess=np.ones(K))


@pytest.fixture(scope="module")
def short(log_small):
    log = log_small.head(600)
    return log, EKFSLAM().run(log)


def test_the_truth_as_reference_gives_the_truth_metrics(short):
    """Equivalence: with the truth itself as the reference, every key equals the truth-based one."""
    log, est = short
    m_ref = reference_metrics(log, est, truth_as_estimate(log, est))
    m = cli_metrics(log, est)
    for k in CLI_KEYS:
        if m[k] is None:
            assert m_ref[k] is None, k
        else:
            assert m_ref[k] == pytest.approx(m[k], rel=1e-12, abs=1e-12), k
    assert m_ref["n_landmarks_compared"] == len(est.landmark_ids)


def test_nis_consistency_and_a_negative_control(short, log_small):
    log, est = short
    ok = nis_consistency(est)
    assert ok["n_nis"] == est.nis_value.size and 0.85 < ok["nis_share_in_band"] <= 1.0
    assert ok["nis_mean_in_band"] is True
    bad = nis_consistency(EKFSLAM(sensor_noise_scale=0.3).run(log))  # told the sensor is 3x better
    assert bad["nis_mean_in_band"] is False and bad["mean_nis"] > 4


def test_epochs_must_be_the_references(short):
    log, est = short
    ref = truth_as_estimate(log, est)
    ref = ref.replace(epochs=ref.epochs[:-1], pose_mean=ref.pose_mean[:-1], pose_cov=ref.pose_cov[:-1],
                      ess=ref.ess[:-1])
    with pytest.raises(EstimateFormatError, match="not an epoch of the reference"):
        reference_metrics(log, est, ref)


def test_cli_on_a_log_without_truth(short, tmp_path, capsys):
    from baselines.smoother import Smoother

    log, _ = short
    bare = log.replace(true_poses=None, true_controls=None, landmarks=None,
                       header={**log.header, "start_pose": [float(v) for v in log.true_poses[0]]})
    lp = save_log(bare, tmp_path / "bare.npz")
    ep = save_estimate(EKFSLAM().run(bare), tmp_path / "ekf.npz")
    rp = save_estimate(Smoother().run(bare), tmp_path / "smoother.npz")
    assert main(["metrics", str(lp), str(ep)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--reference" in err[0]
    assert main(["metrics", str(lp), str(ep), "--reference", str(rp), "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert set(CLI_KEYS) <= set(m) and m["n_nis"] > 0 and 0 < m["ate_raw"] < 1.0
    assert main(["metrics", str(lp), str(ep), "--reference", str(rp)]) == 0
    assert "not the truth" in capsys.readouterr().out
