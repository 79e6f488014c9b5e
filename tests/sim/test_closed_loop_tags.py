"""The closed loop with ``tags`` perception through camera faults (``sim.closed_loop.run_trial``'s
``camera_fault`` hook): COPA on scenarios/circle_demo.yaml (the UGV starts at 3 s, 2 m/s), rendered
frames at 30 Hz into the detector and the estimator, with

- two corrupt frames (one cropped to the wrong size, one of the wrong dtype) at 2.5 s and 3 s:
  skipped and counted (``no_pose_bad_frame``), the trial carries on;
- a 1 s stall of the camera (no frames at all, captures in [5, 6) s);
- 1 s of frames without the bundle (a covered lens: uniform grey, captures in [9, 10) s).

Through each dropout the estimator knows it lost the target (``meas_visible`` false), its position
estimate stays within 0.3 m of the truth (and so it does for the whole trial once the first pose has
arrived), and the target is reacquired within ``REACQUIRE_S`` of the first frame with the bundle.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from common.config import load_vehicle, with_overrides
from experiments.trial import controller_factory
from sim.closed_loop import run_trial
from sim.config import load_sim_config
from sim.metrics import TrialExit
from sim.scenario import load_scenario

DURATION_S = 13.0
CORRUPT = {2.5: "size", 3.0: "dtype"}  # capture time (s) -> how the frame is broken
STALL = (5.0, 6.0)  # captures in [a, b): never delivered
COVERED = (9.0, 10.0)  # captures in [a, b): delivered without the bundle
MAX_ERROR_M = 0.3
REACQUIRE_S = 0.3  # latency (30-80 ms) + a frame period (33 ms) + the first update, with margin
SETTLE_S = 1.0  # from t = 0 until the estimate counts (the first pose arrives after the camera latency)
FRAME_HZ = 30.0


class Faults:
    """The camera faults of the module docstring, as a ``camera_fault`` callable."""

    def __init__(self):
        self.corrupted: list[str] = []
        self._pending = dict(CORRUPT)

    def __call__(self, t_s: float, frame):
        st = frame.stamp_s
        if STALL[0] <= st < STALL[1]:
            return None
        if COVERED[0] <= st < COVERED[1]:
            return dataclasses.replace(frame, image=np.full_like(frame.image, 128))
        for t_c, kind in sorted(self._pending.items()):
            if st >= t_c:
                del self._pending[t_c]
                self.corrupted.append(kind)
                bad = frame.image[:-16] if kind == "size" else frame.image.astype(np.float32)
                return dataclasses.replace(frame, image=bad)
        return frame


@pytest.fixture(scope="module")
def trial():
    vehicle = load_vehicle()
    sc = with_overrides(load_scenario("scenarios/circle_demo.yaml"), "test", duration_s=DURATION_S)
    faults = Faults()
    result = run_trial(sc, controller_factory("copa", vehicle), vehicle, load_sim_config(), record=True,
                       perception="tags", camera_fault=faults)
    return result, faults


def _frames_in(window: tuple[float, float]) -> int:
    return int(round((window[1] - window[0]) * FRAME_HZ))


@pytest.mark.slow  # ~7 s on an idle core
def test_corrupt_frames_are_skipped_and_counted(trial):
    result, faults = trial
    assert result.exit_status is TrialExit.COMPLETED, (result.exit_status, result.error)
    assert faults.corrupted == ["size", "dtype"]
    assert result.counters["no_pose_bad_frame"] == 2
    assert result.metrics.visibility_rate > 0.99


@pytest.mark.slow
def test_through_a_1_s_dropout_the_estimate_stays_within_0_3_m_and_the_target_is_reacquired(trial):
    result, _ = trial
    S = result.series
    t, vis = S["t"], S["meas_visible"]
    err = np.linalg.norm(S["x_meas"][:, 0:3] - S["p_B_in_N"], axis=1)
    c = result.counters
    assert c["sim_camera_frames_withheld"] == pytest.approx(_frames_in(STALL), abs=1)  # the stall happened
    assert c["no_pose_no_tags"] >= _frames_in(COVERED) - 1  # and the covered frames came, without the bundle
    settled = t >= SETTLE_S
    settled[-1] = False  # the trial's final state: no control step saw it
    assert np.all(np.isfinite(err[settled])), "an estimate at every control step"
    assert err[settled].max() <= MAX_ERROR_M, f"max error {err[settled].max():.3f} m at t = {t[settled][err[settled].argmax()]:.2f} s"
    for a, b in (STALL, COVERED):
        during = (t >= a + 0.3) & (t < b)
        assert not vis[during].any(), f"the estimator noticed the loss in [{a}, {b}) s"
        back = t[(t >= b) & vis]
        assert back.size and back[0] - b <= REACQUIRE_S, f"reacquired {back[0] - b if back.size else None} s after {b} s"
        window = (t >= a) & (t < b + 1.0)
        print(f"dropout [{a}, {b}) s: max error {err[window].max():.3f} m, reacquired {back[0] - b:.3f} s after its end")


def test_a_camera_fault_needs_tags_perception():
    vehicle = load_vehicle()
    sc = with_overrides(load_scenario("scenarios/circle_demo.yaml"), "test", duration_s=0.1)
    with pytest.raises(ValueError, match="camera_fault needs perception='tags'"):
        run_trial(sc, controller_factory("copa", vehicle), vehicle, load_sim_config(), camera_fault=lambda t, f: f)
