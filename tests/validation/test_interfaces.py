"""Interfaces an evo user expects: RPE and the error statistics equal evo's, TUM/KITTI trajectories
written by another tool are scored by time association as evo does, the g2o export reads back in GTSAM."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from datasets import save_estimate, save_log
from datasets.errors import TrajectoryFormatError
from validation import metrics as M
from validation.cli import main
from validation.present.export import export_g2o, export_kitti, export_tum, read_kitti, read_tum, tum_lines, write_tum
from validation.runner import run_estimator


@pytest.fixture(scope="module")
def dr_run(log_small):
    return log_small, run_estimator("deadreckoning", {}, log_small, np.random.default_rng(0), seed=0)


@pytest.fixture(scope="module")
def tum_files(dr_run, tmp_path_factory):
    log, est = dr_run
    return export_tum(log, est, tmp_path_factory.mktemp("tum"))


def _evo_pair(true_path, est_path):
    from evo.core import sync
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(true_path))
    traj = file_interface.read_tum_trajectory_file(str(est_path))
    return sync.associate_trajectories(ref, traj)


@pytest.mark.parametrize(("delta", "unit", "all_pairs"),
                         [(1, "frames", False), (7, "frames", False), (7, "frames", True), (5.0, "m", False),
                          (5.0, "m", True)])
def test_rpe_and_statistics_equal_evo(tum_files, dr_run, delta, unit, all_pairs):
    from evo.core import metrics as em

    log, est = dr_run
    ref, traj = _evo_pair(*tum_files)
    evo_unit = em.Unit.frames if unit == "frames" else em.Unit.meters
    truth = log.true_poses[np.asarray(est.epochs)]
    tr, rot, pairs = M.rpe(truth, est.pose_mean, delta, unit, all_pairs)
    assert len(pairs) > 10
    for relation, ours in ((em.PoseRelation.translation_part, tr), (em.PoseRelation.rotation_angle_rad, rot)):
        r = em.RPE(relation, delta, evo_unit, all_pairs=all_pairs)
        r.process_data((ref, traj))
        np.testing.assert_allclose(ours, r.error, rtol=1e-9, atol=1e-9)
        theirs = r.get_all_statistics()
        for k, v in M.error_stats(ours).items():
            assert v == pytest.approx(theirs[k], rel=1e-9, abs=1e-12), k


def test_ate_statistics_equal_evo_ape(tum_files, dr_run):
    from evo.core import metrics as em

    log, est = dr_run
    ref, traj = _evo_pair(*tum_files)
    ape = em.APE(em.PoseRelation.translation_part)
    ape.process_data((ref, traj))
    ours = M.trajectory_metrics(log.true_poses[np.asarray(est.epochs)], est.pose_mean)["stats"]["ate_raw"]
    theirs = ape.get_all_statistics()
    for k, v in ours.items():
        assert v == pytest.approx(theirs[k], rel=1e-9, abs=1e-12), k


def test_rpe_negative_control(dr_run):
    """A trajectory that is the truth moved rigidly has zero RPE (but a large raw ATE); a bent one has not."""
    from datasets.se2 import compose

    log, est = dr_run
    truth = log.true_poses[np.asarray(est.epochs)]
    moved = compose(np.array([3.0, -2.0, 0.4]), truth)
    tr, rot, _ = M.rpe(truth, moved, 1)
    assert np.max(tr) < 1e-9 and np.max(rot) < 1e-9
    assert M.trajectory_metrics(truth, moved)["ate_raw"] > 1.0
    tr_dr, _, _ = M.rpe(truth, est.pose_mean, 1)
    assert np.max(tr_dr) > 1e-3


def test_association_equals_evo(tmp_path, dr_run):
    """Jittered, thinned and shifted timestamps: the same poses are matched as by evo's sync."""
    from evo.core import sync
    from evo.tools import file_interface

    log, est = dr_run
    rng = np.random.default_rng(3)
    keep = np.sort(rng.choice(len(est.epochs), size=len(est.epochs) // 2, replace=False))
    times = np.asarray(est.epochs)[keep] * log.dt + rng.uniform(-0.012, 0.012, size=len(keep))
    path = write_tum(tmp_path / "other.tum", np.sort(times), est.pose_mean[keep])
    all_t = np.arange(log.n_steps + 1) * log.dt
    write_tum(tmp_path / "ref.tum", all_t, log.true_poses)
    ref, traj = sync.associate_trajectories(file_interface.read_tum_trajectory_file(str(tmp_path / "ref.tum")),
                                            file_interface.read_tum_trajectory_file(str(path)))
    stamps, poses = read_tum(path)
    i_ref, i_est = M.associate_stamps(all_t, stamps)
    assert 0 < len(i_est) < len(keep)  # some stamps fell outside 0.01 s
    np.testing.assert_array_equal(traj.timestamps, stamps[i_est])
    np.testing.assert_array_equal(ref.timestamps, all_t[i_ref])


def test_metrics_tum_and_kitti_equal_the_estimates_own(tmp_path, dr_run, capsys):
    log, est = dr_run
    save_log(log, tmp_path / "log.npz")
    save_estimate(est, tmp_path / "est.npz")
    own = M.compute_metrics(log, est).scalars
    assert main(["export", str(tmp_path / "log.npz"), str(tmp_path / "est.npz"), "-o", str(tmp_path / "t")]) == 0
    assert main(["export", str(tmp_path / "log.npz"), str(tmp_path / "est.npz"), "-o", str(tmp_path / "k"),
                 "--format", "kitti"]) == 0
    capsys.readouterr()
    assert main(["metrics", str(tmp_path / "log.npz"), str(tmp_path / "est.npz"), "--stats", "--json"]) == 0
    with_stats = json.loads(capsys.readouterr().out)
    capsys.readouterr()
    outs = []
    for extra in (["--tum", str(tmp_path / "t" / "estimate.tum")], ["--kitti", str(tmp_path / "k" / "estimate.kitti")],
                  ["--kitti", str(tmp_path / "k" / "estimate.kitti"), "--times", str(tmp_path / "k" / "times.txt")]):
        assert main(["metrics", str(tmp_path / "log.npz"), *extra, "--json"]) == 0
        outs.append(json.loads(capsys.readouterr().out))
    for out in outs:
        assert out["association"]["matched"] == len(est.epochs)
        for k in ("ate_raw", "ate_aligned", "final_position_error", "final_heading_error", "max_position_error",
                  "diverged"):
            assert out[k] == pytest.approx(own[k], rel=1e-12, abs=1e-12), k
        for name, stats in with_stats["stats"].items():
            assert out["stats"][name] == pytest.approx(stats, rel=1e-12, abs=1e-12), name
    # the text form too
    assert main(["metrics", str(tmp_path / "log.npz"), "--tum", str(tmp_path / "t" / "estimate.tum")]) == 0
    text = capsys.readouterr().out
    assert "rpe_trans" in text and "associated" in text


def test_metrics_external_bad_input(tmp_path, dr_run, capsys):
    log, est = dr_run
    save_log(log, tmp_path / "log.npz")
    bad = tmp_path / "bad.tum"
    bad.write_text("0 1 2 3\n")
    assert main(["metrics", str(tmp_path / "log.npz"), "--tum", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.tum" in err and "line 1" in err
    far = write_tum(tmp_path / "far.tum", [1e6], [[0, 0, 0]])
    assert main(["metrics", str(tmp_path / "log.npz"), "--tum", str(far)]) == 2
    assert "no pose within" in capsys.readouterr().err
    k = tmp_path / "few.kitti"
    k.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    assert main(["metrics", str(tmp_path / "log.npz"), "--kitti", str(k)]) == 2
    assert "--times" in capsys.readouterr().err
    assert main(["metrics", str(tmp_path / "log.npz")]) == 2


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(-3.14159, 3.14159)), min_size=1,
                max_size=20))
def test_tum_and_kitti_round_trip(tmp_path_factory, rows):
    poses = np.asarray(rows, dtype=float)
    d = tmp_path_factory.mktemp("rt")
    (d / "a.tum").write_text(tum_lines(np.arange(len(poses)) * 0.1, poses))
    t, back = read_tum(d / "a.tum")
    np.testing.assert_allclose(back[:, :2], poses[:, :2], rtol=0, atol=0)
    np.testing.assert_allclose(np.cos(back[:, 2] - poses[:, 2]), 1.0, atol=1e-12)
    from validation.present.export import kitti_lines

    (d / "a.kitti").write_text(kitti_lines(poses))
    back = read_kitti(d / "a.kitti")
    np.testing.assert_array_equal(back[:, :2], poses[:, :2])
    np.testing.assert_allclose(np.cos(back[:, 2] - poses[:, 2]), 1.0, atol=1e-12)


def test_reader_errors_name_file_and_line(tmp_path):
    p = tmp_path / "x.kitti"
    p.write_text("# header\n1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 zero 0 0 1 0\n")
    with pytest.raises(TrajectoryFormatError, match="line 3"):
        read_kitti(p)


def test_kitti_export_reads_in_evo(tmp_path, dr_run):
    from evo.tools import file_interface

    log, est = dr_run
    true_path, est_path, times = export_kitti(log, est, tmp_path)
    traj = file_interface.read_kitti_poses_file(str(est_path))
    np.testing.assert_allclose(traj.positions_xyz[:, :2], est.pose_mean[:, :2], rtol=0, atol=1e-12)
    assert len(np.loadtxt(times)) == len(est.epochs)


def test_g2o_export_reads_back_in_gtsam(tmp_path, log_small):
    """gtsam.readG2o gives the smoother's graph (less its prior): same factors, same error at the same values."""
    import gtsam

    from baselines import Smoother

    path, counts = export_g2o(log_small, None, tmp_path)
    graph, values = gtsam.readG2o(str(path), False)
    _, ours, our_values = Smoother().graph(log_small)
    assert graph.size() == ours.size() - 1 == counts["odometry"] + counts["range_bearing"]
    assert values.size() == our_values.size() == counts["poses"] + counts["landmarks"]
    # map our keys onto gtsam's reading of the g2o ids: pose x(i) -> i, landmark l(j) -> l(landmark id)
    mapped = gtsam.Values()
    for key in our_values.keys():
        s = gtsam.Symbol(key)
        if chr(s.chr()) == "x":
            mapped.insert(int(s.index()), our_values.atPose2(key))
        else:
            mapped.insert(gtsam.symbol("l", int(log_small.landmark_ids[s.index()])), our_values.atPoint2(key))
    prior_error = ours.at(0).error(our_values)
    assert graph.error(mapped) == pytest.approx(ours.error(our_values) - prior_error, rel=1e-9)
    assert graph.error(values) == pytest.approx(graph.error(mapped), rel=1e-9)  # the written initial values
    # and an estimate's poses as initial values
    est = run_estimator("deadreckoning", {}, log_small, np.random.default_rng(0), seed=0)
    path2, _ = export_g2o(log_small, est, tmp_path / "est")
    _, values2 = gtsam.readG2o(str(path2), False)
    np.testing.assert_allclose(values2.atPose2(5).translation(), est.pose_mean[5, :2], atol=1e-12)
