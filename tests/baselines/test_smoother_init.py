"""GTSAM smoother: the second start when dead-reckoning initial values trap Levenberg-Marquardt, and the
optional robust loss on the bearing-range factors (planted gross bearing errors)."""

import dataclasses

import gtsam
import numpy as np
import pytest

from baselines import EKFSLAM, ISAM2Smoother, Smoother
from baselines.smoother import L, X, _pose2, _pose_array
from datasets import ConfigError, get_regime, inverse_observe, simulate, validate_estimate, wrap_angle


def ate(log, est):
    e = est.pose_mean[:, :2] - log.true_poses[est.epochs, :2]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


@dataclasses.dataclass(frozen=True)
class SpiralStart(Smoother):
    """Test hook: the dead-reckoning initial values with a planted heading drift of ``drift`` rad over
    the log (each odometry step's heading change biased by drift / K), landmarks from their first
    sighting at those poses: a start far enough from the solution that LM converges elsewhere."""

    drift: float = 3.0

    def graph(self, log):
        prob, graph, _ = super().graph(log)
        b = self.drift / len(prob.epochs)
        bad = gtsam.Values()
        pose = _pose2(prob.start)
        bad.insert(X(0), pose)
        poses = [prob.start]
        for i, d in enumerate(prob.delta):
            pose = pose.compose(gtsam.Pose2(d[0], d[1], d[2] + b))
            bad.insert(X(i + 1), pose)
            poses.append(_pose_array(pose))
        for o in range(len(prob.obs_lm)):
            j = int(prob.obs_lm[o])
            if prob.used[j] and not bad.exists(L(j)):
                bad.insert(L(j), inverse_observe(poses[prob.obs_epoch[o]], prob.z[o]))
        return prob, graph, bad


@pytest.fixture(scope="module")
def log_two_loops(tools):
    return simulate(tools.small_course(), get_regime("nominal"), loops=2, rng=np.random.default_rng(5), seed=5)


@pytest.fixture(scope="module")
def reference(log_two_loops):
    """The smoother from the honest dead-reckoning start (converges to the MAP estimate here, chi2/dof ~ 1)."""
    return Smoother().run(log_two_loops)


def test_reference_does_not_restart(reference):
    """A consistent simulated log: chi2 per dof ~ 1, under the threshold, so no second start is made."""
    assert 0.8 < reference.info["chi2_per_dof"] < 1.2
    assert reference.info["start"] == "dead reckoning" and "restart" not in reference.info


def test_trapped_without_restart(log_two_loops, reference):
    """Negative control: from the planted start LM stops at a far higher error (the trap is real)."""
    est = SpiralStart(restart="none").run(log_two_loops)
    assert est.info["final_error"] > 100 * reference.info["final_error"]
    assert est.info["chi2_per_dof"] > 100
    assert ate(log_two_loops, est) > 10 * ate(log_two_loops, reference)


@pytest.mark.parametrize("restart", ["ekf", "incremental"])
def test_restart_reaches_the_lower_error_solution(log_two_loops, reference, restart):
    est = validate_estimate(SpiralStart(restart=restart).run(log_two_loops))
    info = est.info
    assert info["start"] == restart
    assert info["restart_final_error"] == info["final_error"] < info["dead_reckoning_final_error"] / 100
    # the same minimum as from the honest start: graph error and poses
    assert info["final_error"] == pytest.approx(reference.info["final_error"], rel=1e-6)
    assert np.max(np.abs(est.pose_mean[:, :2] - reference.pose_mean[:, :2])) < 1e-3
    assert np.max(np.abs(wrap_angle(est.pose_mean[:, 2] - reference.pose_mean[:, 2]))) < 1e-4
    assert 0.8 < info["chi2_per_dof"] < 1.2
    assert np.all(np.isfinite(est.pose_cov))


def test_restart_keeps_the_first_solution_when_it_is_lower(log_two_loops, reference):
    """A forced second start (threshold below any chi2) that finds the same minimum: the first is kept, both
    errors are recorded."""
    est = Smoother(restart_chi2=1e-3).run(log_two_loops)
    assert est.info["restart"] == "ekf"
    assert est.info["restart_final_error"] == pytest.approx(est.info["dead_reckoning_final_error"], rel=1e-8)
    assert est.info["final_error"] == min(est.info["restart_final_error"], est.info["dead_reckoning_final_error"])
    np.testing.assert_allclose(est.pose_mean, reference.pose_mean, atol=1e-6)


def test_second_start_passed_in_equals_running_the_ekf(log_two_loops, tools):
    """The EKF estimate passed in (as a sweep that has run the EKF would) gives the same estimate as
    the smoother running the EKF itself; an estimate of another log is refused."""
    cfg = SpiralStart(restart="ekf")
    own = cfg.run(log_two_loops)
    given = cfg.run(log_two_loops, second_start=EKFSLAM().run(log_two_loops))
    assert own.info["start"] == given.info["start"] == "ekf"
    assert given.info["final_error"] == own.info["final_error"]
    np.testing.assert_array_equal(given.pose_mean, own.pose_mean)
    np.testing.assert_array_equal(given.pose_cov, own.pose_cov)
    other = simulate(tools.small_course(), get_regime("nominal"), loops=1, rng=np.random.default_rng(6), seed=6)
    with pytest.raises(ValueError, match="another log"):
        cfg.run(log_two_loops, second_start=EKFSLAM().run(other))


def test_unconverged_first_start_makes_the_second_start(log_two_loops, reference):
    """A first start stopped by max_iterations is no minimum: the second start is made even when its
    chi2 passes; negative control: converged, the same threshold makes none."""
    capped = Smoother(max_iterations=2, restart_chi2=1e9).run(log_two_loops)
    assert capped.info["restart"] == "ekf" and capped.info["restart_iterations"] >= 1
    assert capped.info["final_error"] == min(capped.info["restart_final_error"],
                                             capped.info["dead_reckoning_final_error"])
    assert "restart" not in Smoother(restart_chi2=1e9).run(log_two_loops).info


def test_implausible_dogleg_solution_is_checked_by_lm(log_two_loops, reference):
    """From the planted start dogleg's solution has chi2/dof far above 1: LM runs from the same start and
    the lower of the two is kept; never with lm_check_sigmas = inf; on the honest start (chi2 ~ 1) no check."""
    est = SpiralStart(restart="none").run(log_two_loops)
    check = est.info["lm_check"]["dead reckoning"]
    assert est.info["final_error"] == min(check["dogleg_final_error"], check["lm_final_error"])
    assert max(check["dogleg_final_error"], check["lm_final_error"]) > 100 * reference.info["final_error"]
    off = SpiralStart(restart="none", lm_check_sigmas=float("inf")).run(log_two_loops)
    assert "lm_check" not in off.info and off.info["final_error"] == check["dogleg_final_error"]
    assert "lm_check" not in reference.info


def test_indeterminate_dogleg_system_falls_back_to_lm(log_two_loops, monkeypatch):
    """Planted: every Dogleg solve raises GTSAM's indeterminate-system error; LM then runs from the same
    start (the result is LM's) and the info says so. Any other error is not caught."""
    real = Smoother._solve

    def failing(self, graph, values, method):
        if method == "dogleg":
            raise RuntimeError("\nIndeterminate linear system detected while working near variable 7")
        return real(self, graph, values, method)

    monkeypatch.setattr(Smoother, "_solve", failing)
    est = Smoother().run(log_two_loops)
    lm = Smoother(optimizer="lm").run(log_two_loops)
    msg = "Indeterminate linear system detected while working near variable 7"
    assert est.info["lm_fallback"] == {"dead reckoning": msg}
    assert est.info["final_error"] == lm.info["final_error"]
    np.testing.assert_array_equal(est.pose_mean, lm.pose_mean)

    def broken(self, graph, values, method):
        raise RuntimeError("something else")

    monkeypatch.setattr(Smoother, "_solve", broken)
    with pytest.raises(RuntimeError, match="something else"):
        Smoother().run(log_two_loops)


# ----------------------------------------------------------------------------------- robust loss


@pytest.fixture(scope="module")
def planted(log_small):
    """``log_small`` with 30 of its 643 observations' bearings moved by +-2 rad (misread-barcode-like gross
    errors, ~230 sigma)."""
    rng = np.random.default_rng(21)
    idx = rng.choice(len(log_small.obs_step), size=30, replace=False)
    b = log_small.obs_bearing.copy()
    b[idx] = wrap_angle(b[idx] + rng.choice([-2.0, 2.0], size=len(idx)))
    return log_small.replace(obs_bearing=b)


@pytest.mark.parametrize("cls", [Smoother, ISAM2Smoother])
@pytest.mark.parametrize("robust, k", [("huber", 1.345), ("cauchy", 2.385)])
def test_robust_loss_resists_gross_bearing_errors(log_small, planted, cls, robust, k):
    plain = cls().run(planted)
    rob = validate_estimate(cls(robust=robust, robust_k=k).run(planted))
    clean = cls().run(log_small)
    # measured (ATE, m): clean 0.40; planted plain 1.6 (smoother) / 1.9 (iSAM2), robust 0.37-0.41
    assert ate(planted, plain) > 2.5 * ate(log_small, clean)  # the planted errors do hurt the plain one
    assert ate(planted, rob) < ate(planted, plain) / 2.5
    assert ate(planted, rob) < 1.25 * ate(log_small, clean)


@pytest.mark.parametrize("cls", [Smoother, ISAM2Smoother])
def test_robust_loss_on_clean_log_is_as_good(log_small, cls):
    plain = cls().run(log_small)
    rob = validate_estimate(cls(robust="huber").run(log_small))
    assert ate(log_small, rob) < 1.1 * ate(log_small, plain) + 0.01
    assert np.all(np.isfinite(rob.pose_cov)) and np.all(np.isfinite(rob.landmark_cov))


@pytest.mark.parametrize("field, value", [("robust", "tukey"), ("robust_k", 0.0), ("restart", "isam2"),
                                          ("restart_chi2", -1.0), ("restart_window", 0)])
def test_config_errors(field, value):
    with pytest.raises(ConfigError):
        Smoother(**{field: value})
    if field.startswith("robust"):
        with pytest.raises(ConfigError):
            ISAM2Smoother(**{field: value})
