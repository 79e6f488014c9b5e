"""StepHook records what the controller did at each step of a real closed loop, unchanged."""

import numpy as np

from common.model import NX


def test_step_hook_sees_every_step_and_the_mpc_plan():
    from common.config import load_vehicle, with_overrides
    from experiments.hooks import StepHook
    from experiments.trial import controller_factory
    from sim.closed_loop import run_trial
    from sim.config import load_sim_config
    from sim.scenario import load_scenario

    vehicle, sim_cfg = load_vehicle(), load_sim_config()
    sc = with_overrides(load_scenario("scenarios/circle_demo.yaml"), duration_s=0.5)
    seen = []

    def on_step(obs, cmd, ctrl):
        seen.append((obs.t_s, cmd.thrust_m_s2, np.array(ctrl.last_solution.x)))

    make = controller_factory("coni", vehicle)
    hooked = run_trial(sc, lambda ref: StepHook(make(ref), on_step), vehicle, sim_cfg, record=True)
    plain = run_trial(sc, make, vehicle, sim_cfg, record=True)
    n = round(0.5 * sim_cfg.rates.controller_hz)
    assert [round(t * sim_cfg.rates.controller_hz) for t, _, _ in seen] == list(range(n))
    assert all(x.shape[1] == NX for _, _, x in seen)
    assert np.array_equal(hooked.series["cmd_thrust"][:n], [c for _, c, _ in seen])
    assert np.array_equal(hooked.series["p_B_in_N"], plain.series["p_B_in_N"])  # recording changes nothing
