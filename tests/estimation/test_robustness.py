"""Outliers, divergence, garbage, stamps out of the history, out-of-order arrival, initialisation."""

from dataclasses import replace

import numpy as np
import pytest

from common.model import ActivePerceptionModel, consistent_image_state
from uav_agent.estimation import EstimatorStatus, RelativeStateEstimator
from uav_agent.perception.types import BundlePose

T_WARM = 2.5


@pytest.fixture
def warm(feeder):
    """An estimator after 2.5 s of the trial (last predict at 2.5 s), and its log."""
    log = feeder(seed=1, t_end=T_WARM)
    return log.estimator, log


def same(e0, e1):
    return np.array_equal(e0.x, e1.x) and np.array_equal(e0.P, e1.P)


def test_outlier_pose_is_gated_counted_and_moves_nothing(warm, harness):
    est, _ = warm
    rng = np.random.default_rng(3)
    e0 = est.estimate()
    jump = harness.synth_pose(harness.trial, T_WARM - 0.046, harness.params, rng, offset_N=np.array([1.0, 0.0, 0.0]))
    assert est.update_tag(jump)
    e1 = est.estimate()
    assert same(e0, e1)
    assert e1.counters.tag_gated == e0.counters.tag_gated + 1
    assert e1.counters.uv_fallback == e0.counters.uv_fallback  # its bearing is off too: rejected
    assert not e1.target_visible and e1.status is EstimatorStatus.NOMINAL
    # a pose whose depth is 40 % off (the bearing intact): the pose is gated, its (u_I, v_I) fused
    good = harness.synth_pose(harness.trial, T_WARM - 0.013, harness.params, rng)
    deep = replace(good, p_N_in_C=1.4 * good.p_N_in_C)
    assert est.update_tag(deep)
    e2 = est.estimate()
    assert e2.counters.tag_gated == e1.counters.tag_gated + 1
    assert e2.counters.uv_fallback == e1.counters.uv_fallback + 1 and e2.target_visible
    assert np.linalg.norm(e2.x[0:3] - e1.x[0:3]) < 0.02


def test_persistently_wrong_poses_reset_the_filter_which_reinitialises(feeder, harness):
    offset = np.array([1.5, 0.0, 0.0])
    hooked = []

    def hook(t, pose):  # from 4 s on the bundle "moved" 1.5 m: the filter must give up and restart
        if t < 4.0:
            return pose
        hooked.append(t)
        p = pose.p_N_in_C - pose.R_C_N @ offset
        fx, fy = harness.params.fx_px, harness.params.fy_px
        return replace(pose, p_N_in_C=p, uv_px=(fx * p[0] / p[2], fy * p[1] / p[2]))

    log = feeder(seed=2, t_end=7.0, pose_hook=hook)
    c = log.counters
    assert c.resets == 1 and "gated" in log.last_estimate.reset_reason
    assert c.tag_gated >= 15
    assert EstimatorStatus.RESET in log.status and log.status[-1] is EstimatorStatus.NOMINAL
    # re-initialised on the new tags: it follows them
    assert np.linalg.norm(log.x[-1, 0:3] - (log.truth_p[-1] + offset)) < 0.1


def test_a_filter_started_on_a_wrong_gimbal_angle_resets_and_reinitialises(feeder, harness):
    # the gimbal readings around the first poses are 15 deg off (as a feedback stamped at the
    # wrong time while the gimbal slews): theta starts wrong, with the attitude made consistent
    # with the pose, so the true readings after it never fit (the filter before this check kept
    # theta 10-15 deg off for ~1.8 s). It must give up on its own, within ~25 readings.
    log = feeder(seed=5, t_end=4.0,
                 gimbal_hook=lambda t, a: a + (np.radians(15.0) if t < 0.15 else 0.0))
    c = log.counters
    assert c.resets >= 1 and "gimbal readings gated" in log.last_estimate.reset_reason
    i_reset = log.status.index(EstimatorStatus.RESET)
    assert log.t[i_reset] < 0.6
    assert log.status[-1] is EstimatorStatus.NOMINAL
    assert abs(log.x[-1, 12] - log.truth_theta[-1]) < np.radians(1.0)
    assert np.linalg.norm(log.x[-1, 0:3] - log.truth_p[-1]) < 0.1


def test_covariance_blow_up_resets_and_says_why(feeder):
    log = feeder(seed=3, t_end=12.0, tags_until=2.0)
    c = log.counters
    assert c.resets == 1 and "position sigma" in log.last_estimate.reset_reason
    assert log.status[-1] is EstimatorStatus.RESET and not log.last_estimate.valid
    i_dr = log.status.index(EstimatorStatus.DEAD_RECKONING)
    i_reset = log.status.index(EstimatorStatus.RESET)
    assert log.t[i_dr] < 2.3 < log.t[i_reset]
    assert log.since[-1] > 9.5  # still counting how long the target has been unseen
    sig = log.sigma[:, 0:3].max(axis=1)
    assert np.all(np.diff(sig[i_dr:i_reset - 1]) >= -1e-9)  # grows monotonically meanwhile


def _bad_poses(good: BundlePose):
    R, p, cov = good.R_C_N, good.p_N_in_C, good.cov
    refl = np.diag([1.0, 1.0, -1.0])
    neg = cov.copy()
    neg[0, 0] = -1.0
    yield replace(good, p_N_in_C=np.array([np.nan, 0.0, 2.0]))
    yield replace(good, R_C_N=np.full((3, 3), np.inf))
    yield replace(good, cov=np.full((6, 6), np.nan))
    yield replace(good, R_C_N=1.1 * R)                      # not orthonormal
    yield replace(good, R_C_N=R @ refl)                     # a reflection
    yield replace(good, p_N_in_C=np.array([p[0], p[1], -1.0]))  # behind the camera
    yield replace(good, cov=neg)                            # not positive definite
    yield replace(good, R_C_N=np.eye(2))                    # wrong shape
    yield replace(good, stamp_s=float("nan"))
    yield None


def test_garbage_is_rejected_counted_and_never_non_finite(warm, harness):
    est, _ = warm
    good = harness.synth_pose(harness.trial, T_WARM - 0.04, harness.params, np.random.default_rng(4))
    e0 = est.estimate()
    bad = list(_bad_poses(good))
    for pose in bad:
        assert est.update_tag(pose) is False
    assert not est.update_attitude(T_WARM, np.array([np.nan, 0, 0, 0]))
    assert not est.update_attitude(T_WARM, np.zeros(4))
    assert not est.update_attitude(T_WARM, np.array([1.0, 0, 0, 0]), np.array([np.inf, 0, 0]))
    assert not est.update_attitude(T_WARM, np.array([1.0, 0, 0, 0]), np.array([100.0, 0, 0]))
    assert not est.update_gimbal(T_WARM, float("nan"))
    assert not est.update_gimbal(float("inf"), 0.1)
    assert not est.update_gimbal(T_WARM, 10.0)
    assert not est.update_gimbal("now", 0.1) and not est.update_attitude(None, "up")
    e1 = est.estimate()
    assert same(e0, e1)
    c = e1.counters
    assert c.tag_invalid == e0.counters.tag_invalid + len(bad)
    assert c.attitude_invalid == e0.counters.attitude_invalid + 5 and c.gimbal_invalid == e0.counters.gimbal_invalid + 4
    # garbage inputs to predict: counted, the last valid ones held
    u = np.array([9.81, 0.0, 0.0, 0.0, 0.0])
    est.predict(T_WARM + 0.01, np.full(5, np.nan), np.zeros(6))
    est.predict(T_WARM + 0.02, u, np.array([np.inf] * 6))
    est.predict(T_WARM + 0.03, np.zeros(3), np.zeros(6))
    est.predict(float("nan"), u, np.zeros(6))
    est.predict(T_WARM, u, np.zeros(6))  # the clock went back
    est.predict("soon", "hover", None)
    e2 = est.estimate()
    assert e2.counters.invalid_inputs == e0.counters.invalid_inputs + 7
    assert np.all(np.isfinite(e2.x)) and np.all(np.isfinite(e2.P)) and e2.valid
    assert e2.stamp_s == pytest.approx(T_WARM + 0.03)
    assert not e2.x.flags.writeable  # the output cannot be changed behind the filter's back


def test_stamps_outside_the_history_and_pending_ones(warm, harness):
    est, _ = warm
    rng = np.random.default_rng(5)
    c0 = est.estimate().counters
    old = harness.synth_pose(harness.trial, T_WARM - 0.5, harness.params, rng)
    ahead = replace(old, stamp_s=T_WARM + 0.5)
    assert est.update_tag(old) is False and est.update_tag(ahead) is False
    c1 = est.estimate().counters
    assert c1.too_old == c0.too_old + 1 and c1.future == c0.future + 1
    # slightly ahead of the last predict (asynchronous arrival): held until the predict reaches it
    assert est.update_attitude(T_WARM + 0.005, np.array([1.0, 0.0, 0.0, 0.0]))
    assert est.estimate().counters.attitude_accepted == c1.attitude_accepted
    est.predict(T_WARM + 0.01, np.array([9.81, 0, 0, 0, 0]), np.zeros(6))
    c2 = est.estimate().counters
    assert c2.attitude_accepted + c2.attitude_gated == c1.attitude_accepted + c1.attitude_gated + 1


@pytest.mark.parametrize("mode,tol", [("refilter", 1e-9), ("linear", 1e-2)])
def test_out_of_order_poses_give_the_in_order_estimate(feeder, harness, est_cfg, mode, tol):
    cfg = est_cfg.model_copy(update={"delayed_update": mode})
    rng = np.random.default_rng(6)
    p1 = harness.synth_pose(harness.trial, T_WARM - 0.071, harness.params, rng)
    p2 = harness.synth_pose(harness.trial, T_WARM - 0.038, harness.params, rng)
    out = []
    for order in ((p1, p2), (p2, p1)):
        est = feeder(seed=1, t_end=T_WARM, cfg=cfg).estimator
        for p in order:
            assert est.update_tag(p)
        out.append(est.estimate())
    assert out[0].counters.tag_accepted == out[1].counters.tag_accepted
    assert np.max(np.abs(out[0].x[0:10] - out[1].x[0:10])) < tol  # m, m/s, quaternion
    assert np.max(np.abs(out[0].P - out[1].P)) < tol * 1e-2


def test_initialises_from_the_first_pose_and_predicts_with_the_model(est_cfg, harness):
    """Before a pose: INITIALISING with a finite placeholder. The first pose (and the gimbal
    reading) initialise; one predict is then exactly the model's RK4 step (ActivePerceptionModel.F)."""
    h = harness
    est = RelativeStateEstimator(est_cfg, h.vehicle)
    u = np.array([9.9, 0.1, -0.05, 0.2, 0.3])
    psi = np.array([0.4, 0.2, 0.0, 0.0, 0.0, 0.1])
    t0 = 1.0
    est.predict(t0, u, psi)
    e = est.estimate()
    assert e.status is EstimatorStatus.INITIALISING and not e.valid and np.all(np.isfinite(e.x))
    assert e.time_since_seen_s == float("inf") and not e.target_visible
    _, _, theta = h.truth_at(h.trial, t0)
    est.update_gimbal(t0, theta)
    pose = h.synth_pose(h.trial, t0, h.params, np.random.default_rng(8))
    assert est.update_tag(pose)
    e0 = est.estimate()
    assert e0.status is EstimatorStatus.NOMINAL and e0.target_visible and e0.time_since_seen_s == 0.0
    p_true, _, _ = h.truth_at(h.trial, t0)
    assert np.linalg.norm(e0.x[0:3] - p_true) < 0.15
    assert np.all(e0.P.diagonal()[3:6] > 0.5 ** 2)  # velocity unknown
    est.predict(t0 + 0.01, u, psi)  # the same Psi: no step of Omega_N
    x1 = est.estimate().x
    F = ActivePerceptionModel(h.params, 0.01).F
    x_model = np.asarray(F(e0.x, u, psi)).ravel()
    idx = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 12]
    assert np.max(np.abs(x1[idx] - x_model[idx])) < 1e-12
    assert np.allclose(x1, consistent_image_state(x1, h.params), atol=1e-12)


def test_predict_gap_and_reset(warm):
    est, _ = warm
    est.predict(T_WARM + 2.0, np.array([9.81, 0, 0, 0, 0]), np.zeros(6))
    e = est.estimate()
    assert e.status is EstimatorStatus.RESET and e.counters.resets == 1 and "predict gap" in e.reset_reason
    assert np.all(np.isfinite(e.x))
    est.reset()
    e = est.estimate()
    assert e.status is EstimatorStatus.INITIALISING and e.counters.resets == 0 and e.counters.tag_accepted == 0


def test_a_stream_with_garbage_stays_finite_and_on_track(feeder):
    """A fifth of the poses corrupted in assorted ways, some predicts with NaN inputs: every
    estimate stays finite (the harness checks each cycle) and the filter stays on the truth."""
    from common.rotations import so3_exp

    rng = np.random.default_rng(9)
    kinds = []

    def hook(t, pose):
        if rng.random() > 0.2:
            return pose
        k = int(rng.integers(6))
        kinds.append(k)
        if k == 0:
            return replace(pose, p_N_in_C=np.array([np.nan, 1.0, 2.0]))
        if k == 1:
            return replace(pose, p_N_in_C=np.array([1e6, -1e6, 1e6]))
        if k == 2:
            return replace(pose, R_C_N=so3_exp(rng.normal(0, 2.0, 3)) @ pose.R_C_N)
        if k == 3:
            return replace(pose, cov=pose.cov * 1e-30)
        if k == 4:
            return replace(pose, cov=pose.cov * 1e30)
        return replace(pose, stamp_s=pose.stamp_s - 5.0)

    bad = tuple(np.round(np.arange(0.5, 6.0, 0.37), 2))
    log = feeder(seed=4, t_end=6.0, pose_hook=hook, bad_inputs=bad)
    c = log.counters
    assert c.tag_invalid >= 1 and c.too_old >= 1 and c.tag_gated >= 1 and c.invalid_inputs == len(bad)
    assert c.resets == 0
    m = log.t > 2.0
    assert np.sqrt(np.mean(log.pos_err()[m] ** 2)) < 0.05
