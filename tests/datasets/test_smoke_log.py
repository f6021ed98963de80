import numpy as np

from datasets import load_log, save_log


def test_small_log_roundtrip(tmp_path, log_small):
    p = save_log(log_small, tmp_path / "a.npz")
    back = load_log(p)
    assert back.sha256 == log_small.sha256
    assert back.n_steps == log_small.n_steps > 1000
    assert len(np.unique(back.obs_landmark)) == 12
    assert np.hypot(*back.true_poses[-1, :2]) < 1.5
