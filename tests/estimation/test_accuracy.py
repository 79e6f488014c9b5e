"""Accuracy against the simulator's truth (RotorPy plant flown by COPA, see conftest.py): steady
state, latency compensation, the two delayed-update methods, a 1 s tag dropout, relative yaw."""

import numpy as np
import pytest

from uav_agent.estimation import EstimatorStatus

STEADY_S = 2.0


def rmse(log, t0=STEADY_S):
    m = log.t > t0
    return float(np.sqrt(np.mean(log.pos_err()[m] ** 2)))


@pytest.fixture(scope="module")
def nominal(feeder):
    return feeder(seed=0)


def test_position_rmse_well_below_the_raw_pose_noise(nominal):
    raw = float(np.sqrt(np.mean(np.square(nominal.raw_err))))  # one frame's pose alone, inverted
    est = rmse(nominal)
    assert 0.04 < raw < 0.1  # the synthetic poses are as noisy as intended (1 deg at ~2.2 m dominates)
    assert est < 0.5 * raw, (est, raw)
    c = nominal.counters
    assert c.tag_gated == 0 and c.resets == 0 and c.too_old == 0 and c.tag_accepted > 550
    assert c.attitude_accepted > 1900 and c.gimbal_accepted > 1900
    m = nominal.t > STEADY_S
    assert all(s is EstimatorStatus.NOMINAL for s, keep in zip(nominal.status, m) if keep)
    assert nominal.visible[m].all() and nominal.since[m].max() < 0.15
    # consistency: the covariance neither hides nor exaggerates the error much
    e = nominal.x[m, 0:3] - nominal.truth_p[m]
    nees = np.mean(np.sum((e / nominal.sigma[m, 0:3]) ** 2, axis=1)) / 3
    assert 0.3 < nees < 2.0, nees
    # (u_I, v_I) are the projection of the estimated pose, the gimbal angle tracks the servo
    assert np.max(np.abs(nominal.x[m, 12] - nominal.truth_theta[m])) < np.radians(1.0)


def test_latency_compensation_beats_applying_at_arrival(nominal, feeder):
    late = feeder(seed=0, at_arrival=True)
    assert rmse(nominal) < 0.6 * rmse(late), (rmse(nominal), rmse(late))


def test_linear_delayed_update_matches_refiltering(nominal, feeder, est_cfg):
    exact = feeder(seed=0, cfg=est_cfg.model_copy(update={"delayed_update": "refilter"}))
    assert abs(rmse(exact) - rmse(nominal)) < 0.1 * rmse(exact)
    m = nominal.t > STEADY_S
    assert np.max(np.linalg.norm(exact.x[m, 0:3] - nominal.x[m, 0:3], axis=1)) < 0.02


def test_dropout_keeps_predicting_and_reacquires(feeder):
    # 10-11 s: the UGV starts turning at 0.5 rad/s (the hardest second: N spins up under the UAV)
    t0, t1 = 10.0, 11.0
    log = feeder(seed=0, dropout=(t0, t1))
    err = log.pos_err()
    during = (log.t >= t0) & (log.t < t1 + 0.1)
    assert err[during].max() < 0.3, err[during].max()
    sig = log.sigma[:, 0:3].max(axis=1)
    i0, i1 = np.searchsorted(log.t, [t0, t1 - 0.005])  # the last cycle before a new frame arrives
    assert sig[i1] > 3.0 * sig[i0]  # the covariance grows through the dropout ...
    assert sig[i1] > 0.5 * err[i1]  # ... about as much as the error does
    i2 = np.searchsorted(log.t, t1 + 0.5)
    assert sig[i2] < 0.5 * sig[i1]  # ... and shrinks again once the tags are back
    assert err[i2:].max() < 0.15
    assert log.status[i1] is EstimatorStatus.DEAD_RECKONING and not log.visible[i1]
    assert 0.95 < log.since[i1] < 1.1  # told how long the target has been unseen
    assert log.status[i2] is EstimatorStatus.NOMINAL and log.visible[i2]
    assert log.counters.resets == 0


def test_relative_yaw_converges_from_the_tags_alone(harness):
    """The first pose is 8 deg off in yaw (and says so in its covariance); the autopilot's
    attitude comes in a world frame turned by 1 rad (its yaw is of no use): the tags bring the
    relative yaw in."""
    h = harness

    def run(world_yaw):
        rng = np.random.default_rng(7)
        first = []

        def hook(t, pose):
            if first:
                return pose
            first.append(t)
            cov = np.diag([np.radians(6.0) ** 2] * 3 + [0.01 ** 2] * 2 + [0.03 ** 2])
            return h.synth_pose(h.trial, t, h.params, rng, cov=cov, yaw_error_rad=np.radians(8.0))

        return h.feed(h.trial, h.vehicle, h.params, seed=0, t_end=4.0, latency=(0.05, 0.05), pose_hook=hook,
                      world_yaw_rad=world_yaw)

    log = run(1.0)
    yaw = np.degrees(log.yaw_err_rad())
    k0 = int(np.argmax([s is not EstimatorStatus.INITIALISING for s in log.status]))
    assert yaw[k0] > 3.0  # started off the first pose's yaw
    assert yaw[k0 + 100:].max() < 1.5 and np.sqrt(np.mean(yaw[k0 + 100:] ** 2)) < 0.7
    log0 = run(0.0)
    assert np.allclose(log0.x, log.x, atol=1e-9)  # W's yaw never enters
