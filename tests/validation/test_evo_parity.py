"""evo parity of ``metrics``: two trajectory files without a log, evo's alignments (-a, -s, -as, --align-origin,
--n-to-align), --t-offset, the result zip (read back with evo's own load_res_file), --plot, the z warning; each
number against evo 1.38 run on the same files (to 1e-6)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from datasets.se2 import align_se2, align_sim2, rotation
from validation.cli import main
from validation.present.export import kitti_lines, tum_lines, write_tum

evo = pytest.importorskip("evo")  # in the test extra; skipped only where evo is not installed


def _path(n=240, seed=3):
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 4 * np.pi, n)
    x, y = 40 * np.sin(s / 2), 25 * np.sin(s)
    phi = np.arctan2(np.gradient(y), np.gradient(x))
    ref = np.column_stack([x, y, phi])
    theta, scale, t = 0.4, 1.25, np.array([3.0, -7.0])
    est = np.column_stack([scale * (ref[:, :2] @ rotation(theta).T) + t, ref[:, 2] + theta])
    est[:, :2] += rng.normal(0, 0.4, (n, 2)) + np.linspace(0, 1, n)[:, None] * [2.0, -1.0]  # noise and drift
    est[:, 2] += rng.normal(0, 0.02, n)
    return ref, est


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("evo")
    ref, est = _path()
    t_ref = np.arange(len(ref)) * 0.1
    t_est = t_ref + np.random.default_rng(1).uniform(-0.004, 0.004, len(ref))  # jitter within max_diff
    write_tum(d / "ref.tum", t_ref, ref)
    write_tum(d / "est.tum", t_est, est[:-7])  if False else write_tum(d / "est.tum", t_est[5:], est[5:])
    write_tum(d / "late.tum", t_est[5:] - 0.05, est[5:])  # the same estimate, stamped 0.05 s early
    (d / "ref.kitti").write_text(kitti_lines(ref))
    (d / "est.kitti").write_text(kitti_lines(est))
    return d


def _evo_ape_rpe(ref_path, est_path, kind="tum", t_offset=0.0, **opts):
    from evo.core import metrics as em
    from evo.core import sync
    from evo.main_ape import ape
    from evo.main_rpe import rpe
    from evo.tools import file_interface as fi

    def load():
        if kind == "tum":
            r, e = fi.read_tum_trajectory_file(str(ref_path)), fi.read_tum_trajectory_file(str(est_path))
            return sync.associate_trajectories(r, e, max_diff=0.01, offset_2=t_offset)
        return fi.read_kitti_poses_file(str(ref_path)), fi.read_kitti_poses_file(str(est_path))

    a = ape(*load(), em.PoseRelation.translation_part, **opts)
    r = rpe(*load(), em.PoseRelation.translation_part, delta=1, delta_unit=em.Unit.frames, **opts)
    return a, r


def _ours(capsys, *argv):
    capsys.readouterr()
    assert main(["metrics", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


OPTIONS = [({}, []), ({"align": True}, ["-a"]), ({"correct_scale": True}, ["-s"]),
           ({"align": True, "correct_scale": True}, ["-a", "-s"]), ({"align_origin": True}, ["--align-origin"]),
           ({"align": True, "n_to_align": 40}, ["-a", "--n-to-align", "40"]),
           ({"align": True, "correct_scale": True, "n_to_align": 40}, ["-a", "-s", "--n-to-align", "40"])]


@pytest.mark.parametrize(("opts", "argv"), OPTIONS, ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_two_tum_files_match_evo_ape_and_rpe(files, capsys, tmp_path, opts, argv):
    from evo.tools.file_interface import load_res_file

    zpath = tmp_path / "res.zip"
    m = _ours(capsys, "--ref-tum", str(files / "ref.tum"), "--est-tum", str(files / "est.tum"), *argv,
              "--save-results", str(zpath))
    a, r = _evo_ape_rpe(files / "ref.tum", files / "est.tum", **opts)
    assert m["ape"]["poses"] == len(a.np_arrays["error_array"]) > 200
    for k, v in a.stats.items():
        assert m["ape"]["stats"][k] == pytest.approx(v, rel=1e-9, abs=1e-6), k
    for k in ("rmse", "mean", "median", "std", "max", "min"):
        assert m["stats"]["rpe_trans"][k] == pytest.approx(r.stats[k], rel=1e-9, abs=1e-6), k
    res = load_res_file(zpath, load_trajectories=True)  # evo's own reader
    for k, v in a.stats.items():
        assert res.stats[k] == pytest.approx(v, rel=1e-9, abs=1e-6), k
    np.testing.assert_allclose(res.np_arrays["error_array"], a.np_arrays["error_array"], atol=1e-6)
    for name in ("timestamps", "seconds_from_start", "distances_from_start", "distances"):
        np.testing.assert_allclose(res.np_arrays[name], a.np_arrays[name], atol=1e-6, err_msg=name)
    if "alignment_transformation_sim3" in a.np_arrays:
        np.testing.assert_allclose(res.np_arrays["alignment_transformation_sim3"],
                                   a.np_arrays["alignment_transformation_sim3"], atol=1e-6)
    assert res.info["title"] == a.info["title"] and res.info["label"] == a.info["label"]
    assert {"ref", "est"} <= set(res.trajectories)


def test_t_offset_matches_evo(files, capsys):
    m = _ours(capsys, "--ref-tum", str(files / "ref.tum"), "--est-tum", str(files / "late.tum"), "-a",
              "--t-offset", "0.05")
    a, _ = _evo_ape_rpe(files / "ref.tum", files / "late.tum", t_offset=0.05, align=True)
    assert m["ape"]["poses"] == len(a.np_arrays["error_array"]) > 200
    assert m["ape"]["stats"]["rmse"] == pytest.approx(a.stats["rmse"], abs=1e-6)
    capsys.readouterr()  # without the offset nothing pairs within 0.01 s: one line naming the file, exit 2
    assert main(["metrics", "--ref-tum", str(files / "ref.tum"), "--est-tum", str(files / "late.tum")]) == 2
    err = capsys.readouterr().err
    assert "late.tum" in err and "no pose within" in err


@pytest.mark.parametrize(("opts", "argv"), OPTIONS[:5], ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_two_kitti_files_match_evo(files, capsys, opts, argv):
    m = _ours(capsys, "--ref-kitti", str(files / "ref.kitti"), "--est-kitti", str(files / "est.kitti"), *argv)
    a, r = _evo_ape_rpe(files / "ref.kitti", files / "est.kitti", kind="kitti", **opts)
    for k, v in a.stats.items():
        assert m["ape"]["stats"][k] == pytest.approx(v, rel=1e-9, abs=1e-6), k
    assert m["stats"]["rpe_trans"]["rmse"] == pytest.approx(r.stats["rmse"], abs=1e-6)


def test_log_and_tum_with_alignment_match_evo(tmp_path, capsys, log_small):
    from datasets import save_estimate, save_log
    from validation.present.export import export_tum
    from validation.runner import run_estimator

    est = run_estimator("deadreckoning", {}, log_small, np.random.default_rng(0), seed=0)
    save_log(log_small, tmp_path / "log.npz")
    save_estimate(est, tmp_path / "est.npz")
    true_path, est_path = export_tum(log_small, est, tmp_path / "tum")
    a, _ = _evo_ape_rpe(true_path, est_path, align=True, correct_scale=True)
    by_file = _ours(capsys, str(tmp_path / "log.npz"), "--tum", str(est_path), "-a", "-s")
    by_est = _ours(capsys, str(tmp_path / "log.npz"), str(tmp_path / "est.npz"), "-a", "-s")
    for m in (by_file, by_est):
        assert m["ape"]["stats"]["rmse"] == pytest.approx(a.stats["rmse"], abs=1e-6)
        sim3 = a.np_arrays["alignment_transformation_sim3"]
        assert m["ape"]["scale"] == pytest.approx(np.linalg.norm(sim3[:3, 0]), rel=1e-6)


def test_sim2_recovers_a_known_similarity():
    ref, _ = _path()
    theta, s, t = -1.1, 0.7, np.array([10.0, 4.0])
    est = (ref[:, :2] - t) @ rotation(-theta).T / s  # so that s R est + t = ref exactly
    th, tt, ss = align_sim2(est, ref[:, :2])
    assert (th, ss) == (pytest.approx(theta, abs=1e-12), pytest.approx(s, rel=1e-12))
    np.testing.assert_allclose(tt, t, atol=1e-9)
    th2, tt2 = align_se2(est, ref[:, :2])  # the SE(2) fit is unchanged by the shared code
    assert th2 == pytest.approx(theta, abs=1e-12)


def test_plot_is_written_and_nonzero_z_warns(files, tmp_path, capsys):
    ref, est = _path()
    t = np.arange(len(ref)) * 0.1
    lines = tum_lines(t, est).splitlines()
    lifted = []
    for line in lines:
        v = line.split()
        v[3] = "0.5"
        lifted.append(" ".join(v))
    (tmp_path / "z.tum").write_text("\n".join(lifted) + "\n")
    png = tmp_path / "ape.png"
    assert main(["metrics", "--ref-tum", str(files / "ref.tum"), "--est-tum", str(tmp_path / "z.tum"), "-a",
                 "--plot", str(png)]) == 0
    out, err = capsys.readouterr()
    assert "warning" in err and "z is not zero" in err and "z.tum" in err and "0.5" in err
    assert png.read_bytes()[:4] == b"\x89PNG" and "wrote plot" in out
    assert main(["metrics", "--ref-tum", str(files / "ref.tum"), "--est-tum", str(tmp_path / "z.tum"), "-a",
                 "--plot", str(png)]) == 0  # its own plot is replaced without --force


@pytest.mark.parametrize("argv", [["--ref-tum", "R", "--est-tum", "E", "-a", "--align-origin"],
                                  ["--ref-tum", "R", "--est-tum", "E", "--n-to-align", "0", "-a"],
                                  ["--ref-tum", "R", "--est-tum", "E", "--n-to-align", "5"],
                                  ["--ref-tum", "R"], ["LOG", "--ref-tum", "R", "--est-tum", "E"]])
def test_bad_option_combinations_exit_2(argv, capsys):
    assert main(["metrics", *argv]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_evo_res_reads_the_result_zip(files, tmp_path, capsys):
    """evo's own command-line reader of result zips (evo_res) prints our statistics."""
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    exe = shutil.which("evo_res", path=str(Path(sys.executable).parent)) or shutil.which("evo_res")
    if exe is None:
        pytest.skip("evo_res is not installed beside this interpreter")
    z = tmp_path / "ape.zip"
    m = _ours(capsys, "--ref-tum", str(files / "ref.tum"), "--est-tum", str(files / "est.tum"), "-a", "-s",
              "--save-results", str(z))
    env = dict(os.environ, HOME=str(tmp_path), MPLBACKEND="Agg")  # evo writes its settings under HOME
    proc = subprocess.run([exe, str(z), "--no_warnings"], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "Sim(3) Umeyama" in proc.stdout and f"{m['ape']['stats']['rmse']:.6f}" in proc.stdout
