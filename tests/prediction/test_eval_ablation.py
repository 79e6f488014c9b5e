"""E_c(h), the block bootstrap, the simulated logs, the McNemar test of the ablation, the CLI."""

import numpy as np
import pytest

from uav_agent.prediction.evaluate import block_bootstrap, ec_from_errors, squared_normalized_errors


def test_ec_definition():
    truth = np.zeros((100, 20, 2))
    pred = truth.copy()
    pred[..., 0] = 2.0  # a_x off by 2 = 1 sigma; omega_z exact
    e = squared_normalized_errors(pred, truth, np.array([2.0, 0.5]))
    assert np.allclose(ec_from_errors(e), 1.0)
    assert np.allclose(ec_from_errors(squared_normalized_errors(truth, truth, [1.0, 1.0])), 0.0)


def test_block_bootstrap_brackets_estimate():
    r = np.random.default_rng(0)
    e_a = r.exponential(1.0, (2000, 3))
    e_b = 2.0 * e_a
    ba, bb = block_bootstrap(e_a, e_b, block=50, n_boot=300, seed=1)
    est = ec_from_errors(e_a)
    lo, hi = np.percentile(ba, [2.5, 97.5], axis=0)
    assert np.all(lo < est) and np.all(est < hi)
    assert np.allclose(bb / ba, np.sqrt(2.0))  # paired resamples


def test_record_sim_log_is_readable(sim_log_path):
    from uav_agent.prediction.data import read_log

    text = sim_log_path.read_text().splitlines()
    assert text[0].startswith("t,v_x,a_x,omega_z,") and "a_x_true" in text[0]
    log = read_log(sim_log_path)
    seg = log.segments[0]
    assert np.allclose(np.diff(seg["t"]), 0.02, atol=1e-6)
    # the estimator's a_x follows the truth (noisy and lagged, not unrelated)
    assert np.corrcoef(seg["a_x"], seg["a_x_true"])[0, 1] > 0.8
    assert np.corrcoef(seg["omega_z"], seg["omega_z_true"])[0, 1] > 0.95


def test_command_profile_switching():
    from uav_agent.prediction.config import load_predictor_config
    from sim.ugv_log import command_profile

    prof = load_predictor_config().record_sim.profiles["periodic10"]
    s, w, sw = command_profile(prof, 60.0, 0.01, np.random.default_rng(0), 10.0)
    assert np.allclose(sw, np.arange(0, 60, 10.0))
    assert len(np.unique(s)) == 6  # steps only


def test_mcnemar_matches_paper():
    from experiments.ablation import mcnemar

    chi2, p = mcnemar(16, 5)
    assert chi2 == pytest.approx(4.762, abs=1e-3) and p == pytest.approx(0.029, abs=1e-3)
    assert mcnemar(0, 0) == (0.0, 1.0)


def test_cli_registers_predictor_commands(tmp_path, monkeypatch):
    from experiments.cli import build_parser

    monkeypatch.chdir(tmp_path)  # input files are checked where the command line is parsed
    for name in ("x.csv", "m.pt"):
        (tmp_path / name).write_text("")
    parser = build_parser()  # uav_agent.cli's predictor commands + experiments.predictor_cli's
    a = parser.parse_args(["predictor", "train", "--data", "x.csv", "--out", "d", "--epochs", "3", "--device", "cpu"])
    assert a.epochs == 3 and callable(a.func)
    a = parser.parse_args(["predictor", "eval", "--log", "a.csv", "--log", "b.csv", "--out", "d"])
    assert [str(p) for p in a.log] == ["a.csv", "b.csv"]
    a = parser.parse_args(["predictor", "record-sim", "--minutes", "1", "--seed", "2", "--out", "f.csv"])
    assert a.minutes == 1.0 and callable(a.func)
    a = parser.parse_args(["predictor", "export", "--model", "m.pt"])
    assert str(a.model) == "m.pt" and a.out is None and callable(a.func)


def test_ablation_command_and_pairing():
    import argparse

    from experiments.ablation import build_jobs, motion_changes, register_ablation, summarize

    parser = argparse.ArgumentParser()
    register_ablation(parser.add_subparsers())
    a = parser.parse_args(["ablation", "--trials", "3", "--seed", "4", "--out", "o", "--duration", "20"])
    jobs = build_jobs(a)
    assert [(j.trial, j.predictor) for j in jobs[:2]] == [(0, "zoh"), (0, "tcn")]
    assert jobs[0].scenario == jobs[1].scenario and jobs[0].scenario != jobs[2].scenario
    assert jobs[0].scenario["duration_s"] == 20.0
    # the ablation flies the deployed signal chain (odometry) unless told otherwise
    assert {j.ugv_motion for j in jobs} == {"odometry"}
    b = parser.parse_args(["ablation", "--trials", "1", "--out", "o", "--ugv-motion", "truth"])
    assert {j.ugv_motion for j in build_jobs(b)} == {"truth"}
    assert motion_changes([(0, 1.0, 0.5), (10, 12.0, -2.0)], 10.0, 1.0) == [(10.0, 9.0, 1.5)]
    rows = []
    for t, (z, c) in enumerate([("success", "success"), ("out_of_fov", "success"), ("success", "out_of_range")]):
        for p, o in (("zoh", z), ("tcn", c)):
            rows.append({"trial": t, "predictor": p, "outcome": o, "rmse_m": 0.3, "max_error_m": 0.7,
                         "visibility_rate": 1.0, "controller_ms_p50": 1.0, "events": []})
    s = summarize(rows)
    assert (s["trials"], s["zoh_successes"], s["tcn_successes"]) == (3, 2, 2)
    assert (s["discordant_favor_tcn"], s["discordant_favor_zoh"]) == (1, 1)
    assert s["exceedance_rate"]["zoh"]["0.6"] == 1.0
    from experiments.ablation import event_exceedance

    ev = event_exceedance([{"max_error_zoh_m": 0.9, "max_error_tcn_m": 0.5},
                           {"max_error_zoh_m": 0.7, "max_error_tcn_m": float("nan")},
                           {"max_error_zoh_m": 0.3, "max_error_tcn_m": 1.2}])
    assert ev["zoh"] == pytest.approx({"0.6": 2 / 3, "0.8": 1 / 3, "1.0": 0.0})
    assert ev["tcn"] == pytest.approx({"0.6": 0.5, "0.8": 0.5, "1.0": 0.5})  # the NaN is left out


def test_held_command_forecast_is_the_plant_model():
    from common.config import load_vehicle
    from sim.ugv import UGVPlant
    from uav_agent.prediction.config import WindowConfig
    from uav_agent.prediction.evaluate import held_command_forecast

    ugv, win = load_vehicle().ugv, WindowConfig()
    states = [(2.0, 0.1, 8.0, -0.5), (9.0, 0.3, 9.0, 0.3), (6.0, -0.2, 0.0, 1.0)]  # v, w, v_cmd, w_cmd
    v, w, vc, wc = (np.array(c) for c in zip(*states))
    ref = held_command_forecast(ugv, v, w, vc, wc, win, 0.005)
    assert ref.shape == (3, 20, 2)
    for n, (v0, w0, v1, w1) in enumerate(states):
        plant = UGVPlant(ugv, (0.0, 0.0), 0.0, v0_m_s=v0, omega0_rad_s=w0)
        plant.set_command(v1, w1)
        v_at = [plant.state.v_x]
        for _ in range(400):
            v_at.append(plant.step(0.005).v_x)
        v_at = np.array(v_at)
        k = 20 * np.arange(1, 21)  # 0.1 s = 20 steps of 5 ms; a_x over the 20 ms before
        assert np.allclose(ref[n, :, 0], (v_at[k] - v_at[k - 4]) / 0.02, atol=1e-9)
    assert np.allclose(ref[1], [0.0, 0.3])  # in steady state: no acceleration, the commanded yaw rate
    assert np.all(ref[0, :5, 0] == pytest.approx(3.0))  # a big speed step: the acceleration limit
    assert np.all(np.abs(ref[2, :, 1]) <= 1.0 + 1e-12)


def test_eval_reports_the_held_command_reference_on_sim_logs_only(sim_log_path, tmp_path):
    from uav_agent.prediction.data import read_log, write_log
    from uav_agent.prediction.evaluate import evaluate_logs

    s = evaluate_logs([sim_log_path], bootstrap=20)
    ref = s["held_command"]
    assert len(ref["ec"]) == 20 and ref["ec"][0] < s["zoh"][0]  # it knows the current command
    assert ref["reduction_at_2s"] == pytest.approx(1 - ref["ec"][-1] / s["zoh"][-1])
    seg = read_log(sim_log_path).segments[0]
    plain = write_log(tmp_path / "robot.csv", {k: seg[k] for k in ("t", "v_x", "a_x", "omega_z")})
    assert evaluate_logs([plain], bootstrap=20)["held_command"] is None
