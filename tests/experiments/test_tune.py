"""copa experiment tune: the composite loss, the search spaces, and a small real study on SQLite
that is interrupted (a trial left RUNNING), resumed to an exact count, exported and flown."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from experiments.tuning.loss import composite_loss, scenario_terms
from experiments.tuning.space import SPACES, apply, base_values, search_space

ROOT = Path(__file__).resolve().parents[2]


def copa(*args, timeout=240):
    env = {**os.environ, "MPLBACKEND": "Agg", "COLUMNS": "120", "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "experiments.cli", *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=timeout)


def test_composite_loss_is_the_papers():
    ok = {"rmse_m": 0.3, "mean_image_distance_px": 64.0, "visibility_rate": 0.9, "outcome": "out_of_fov"}
    lost = {"rmse_m": 1.2, "mean_image_distance_px": 200.0, "visibility_rate": 0.5, "outcome": "out_of_range"}
    blind = {"rmse_m": float("nan"), "mean_image_distance_px": float("nan"), "visibility_rate": 0.0, "outcome": "failed"}
    assert scenario_terms(ok, 400.0) == {"rmse_m": 0.3, "mean_image_distance_px": 64.0,
                                         "fov_exit_fraction": pytest.approx(0.1), "failed": 0.0}
    loss, terms = composite_loss([ok, lost], 400.0)
    assert loss == pytest.approx(((0.3 + 5 * 64 / 320 + 0.1) + (1.2 + 5 * 200 / 320 + 0.5 + 50)) / 2)
    assert terms["failed"] == 0.5
    assert composite_loss([blind], 400.0)[0] == pytest.approx(5.0 + 5 * 400 / 320 + 1.0 + 50)


def test_search_spaces_follow_the_paper_around_the_shipped_configs():
    from uav_agent.control.config import load_mpc_config

    coni = set(SPACES["coni"][i].name for i in range(len(SPACES["coni"])))
    names = {m: {p.name for p in ps} for m, ps in SPACES.items()}
    assert coni == {"Q.position_xy", "Q.position_z", "Q.velocity_xy", "Q.velocity_z", "Q.tilt", "R.thrust",
                    "R.body_rate_xy", "R.body_rate_z"}
    assert names["coni-poi"] - coni == {"Q.image_u", "Q.image_v"}
    assert names["coni-pid"] - coni == {"Q.yaw", "pid.kp", "pid.ki", "pid.kd"}
    assert names["copa"] - coni == {"Q.image_u", "Q.image_v", "Q.gimbal_angle", "R.gimbal_rate"}
    for method in SPACES:
        base = load_mpc_config(method)
        space, centre = search_space(method, base), base_values(method, base)
        for name, d in space.items():
            assert d.log and d.low == pytest.approx(centre[name] / 10) and d.high == pytest.approx(centre[name] * 10)
        assert apply(method, base, centre).model_dump() == base.model_dump()  # the centre is the base config
    base = load_mpc_config("copa")
    moved = apply("copa", base, {"Q.position_xy": 3.0, "R.gimbal_rate": 0.4})
    assert moved.Q.position[:2] == (3.0, 3.0) and moved.Q.position[2] == base.Q.position[2]
    assert moved.R.gimbal_rate == 0.4


@pytest.mark.slow
def test_small_study_resumed_to_an_exact_count_exports_weights_that_compare_flies(tmp_path):
    import optuna
    from optuna.trial import TrialState

    from uav_agent.control.config import MPCConfig, load_mpc_config

    out = tmp_path / "tune"
    common = ("experiment", "tune", "--method", "coni", "--scenarios", "1", "--duration", "2", "--out", str(out))
    r = copa(*common, "--trials", "2", "--workers", "2")
    assert r.returncode == 0, r.stderr[-2000:]
    storage = f"sqlite:///{out / 'study.db'}"
    study = optuna.load_study(study_name="coni", storage=storage)
    assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 2
    # an interrupted run leaves a trial RUNNING: the resumed study finishes it, with its own parameters
    left = study.ask(search_space("coni", load_mpc_config("coni")))
    r = copa(*common, "--trials", "3")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "--resume" in r.stderr
    r = copa(*common, "--trials", "3", "--resume", "--workers", "1")
    assert r.returncode == 0, r.stderr[-2000:]
    trials = optuna.load_study(study_name="coni", storage=storage).trials
    assert [(t.number, t.state) for t in trials] == [(n, TrialState.COMPLETE) for n in range(3)]
    assert trials[left.number].params == left.params
    best = min(trials, key=lambda t: t.value)
    cfg = load_mpc_config(out / "coni" / "best.yaml")
    assert isinstance(cfg, MPCConfig) and cfg.method == "coni"
    assert cfg.model_dump() == apply("coni", load_mpc_config("coni"), best.params).model_dump()
    report = (out / "report.md").read_text()
    assert "convergence.png" in report and "Q.position_xy" in report and (out / "convergence.png").stat().st_size > 5000
    assert "Envelope of the best trial" in report and "Made at commit" in report
    # the exported file is what --weights takes
    cmp_out = tmp_path / "cmp"
    r = copa("experiment", "compare", "--trials", "1", "--duration", "2", "--methods", "coni", "--workers", "1",
             "--weights", str(out / "coni" / "best.yaml"), "--out", str(cmp_out))
    assert r.returncode == 0, r.stderr[-2000:]
    assert str(out / "coni" / "best.yaml") in (cmp_out / "report.md").read_text()
    r = copa("experiment", "compare", "--trials", "1", "--methods", "copa", "--weights", str(out / "coni" / "best.yaml"),
             "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "'coni'" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_weights_options_validate_in_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("method: coni\nQ:\n  tilt: .inf\n")
    r = copa("experiment", "compare", "--weights", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "--weights" in r.stderr and "Traceback" not in r.stderr
    r = copa("experiment", "compare", "--weights", f"copa={ROOT / 'configs/mpc/coni.yaml'}", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "not 'copa'" in r.stderr
