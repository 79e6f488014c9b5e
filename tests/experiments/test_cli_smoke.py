"""The CLI commands as a user runs them (subprocesses), on short durations."""

import json
import os
import subprocess
import sys
from pathlib import Path


ROOT = Path(__file__).resolve().parents[2]


def copa(*args, timeout=240):
    env = {**os.environ, "MPLBACKEND": "Agg", "COLUMNS": "120"}
    return subprocess.run(
        [sys.executable, "-m", "experiments.cli", *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout
    )


def test_help_lists_the_commands():
    r = copa("--help")
    assert r.returncode == 0
    for cmd in ("demo", "experiment", "bench"):
        assert cmd in r.stdout
    for sub in (("experiment", "compare", "--help"), ("experiment", "figure8", "--help"), ("demo", "--help"), ("bench", "--help")):
        r = copa(*sub)
        assert r.returncode == 0, r.stderr
        assert "--out" in r.stdout or "--json" in r.stdout


def test_unknown_method_is_rejected():
    r = copa("experiment", "compare", "--trials", "1", "--methods", "copa,nope", "--out", "/tmp/x")
    assert r.returncode == 2
    assert "nope" in r.stderr


def test_compare_writes_summary_csv_figures_and_report(tmp_path):
    out = tmp_path / "cmp"
    r = copa("experiment", "compare", "--trials", "2", "--seed", "3", "--duration", "3", "--methods", "copa,coni-pid",
             "--workers", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr + r.stdout
    s = json.loads((out / "summary.json").read_text())
    for m in ("copa", "coni-pid"):
        e = s["methods"][m]
        for key in ("trials", "successes", "out_of_fov", "out_of_range", "rmse_mean_m", "visibility_rate",
                    "median_image_distance_px", "mean_image_distance_px"):
            assert key in e
        assert e["trials"] == 2
        assert e["successes"] + e["out_of_fov"] + e["out_of_range"] + e["failed"] == 2
        assert 0.0 <= e["visibility_rate"] <= 1.0
    rows = (out / "trials.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 4
    for png in ("image_scatter.png", "rmse_distribution.png", "outcomes.png"):
        assert (out / png).stat().st_size > 10_000
    report = (out / "report.md").read_text()
    assert "paper" in report and "failed (crash)" in report and "## Envelope" in report
    env = s["envelope"]
    assert env["definition"]["window_s"] == 0.1 and env["definition"]["accel_max_m_s2"] == 3.0
    for m in ("copa", "coni-pid"):
        e = env["methods"][m]
        assert e["trials"] == 2 and e["windows"] == 2 * 30  # 3 s = 30 windows of 0.1 s per trial
        assert 0.0 <= e["uav_over_fraction"] <= 1.0 and 0.0 <= e["ugv_over_fraction"] <= 1.0
    assert set(s["baseline_failed_copa_succeeded"]) == {"coni-pid"}
    assert s["config"]["ugv_lateral_accel_limit_m_s2"] == 3.0
    check_provenance(s, ["experiment", "compare", "--trials", "2"])


def check_provenance(summary: dict, argv_start: list[str]) -> None:
    """The summary names the command line and the commit it was made at (this checkout's HEAD)."""
    p = summary["provenance"]
    assert p["argv"][:len(argv_start)] == argv_start and p["command"].startswith("copa " + " ".join(argv_start))
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:
        assert p["commit"] == head.stdout.strip() and isinstance(p["dirty"], bool)
    else:
        assert p["commit"] is None


def test_compare_flies_the_same_trials_without_the_ugv_grip_limit():
    from experiments.cli import build_parser
    from experiments.compare import _grip, build_jobs

    jobs = {}
    for name in ("random", "random_no_grip"):
        args = build_parser().parse_args(["experiment", "compare", "--trials", "2", "--scenario",
                                          f"scenarios/{name}.yaml", "--out", "unused"])
        jobs[name] = build_jobs(args)
    assert _grip(jobs["random"]) == 3.0 and _grip(jobs["random_no_grip"]) is None
    for a, b in zip(jobs["random"], jobs["random_no_grip"]):
        assert a.scenario["seed"] == b.scenario["seed"] and a.scenario["ugv_motion"]["kind"] == "random"
        assert {**a.scenario["ugv_motion"], "lateral_accel_limit_m_s2": None} == b.scenario["ugv_motion"]


def test_figure8_writes_the_table(tmp_path):
    out = tmp_path / "f8"
    r = copa("experiment", "figure8", "--duration", "2", "--methods", "copa", "--workers", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr + r.stdout
    cells = json.loads((out / "summary.json").read_text())["cells"]
    assert {(c["shape"], c["scale"]) for c in cells} == {(a, b) for a in ("standard", "eccentric") for b in ("small", "medium", "large")}
    for c in cells:
        assert set(c) >= {"shape", "scale", "method", "out_of_range", "rmse_m", "visibility_rate",
                          "mean_image_distance_px", "std_image_distance_px"}
    assert "Tracking RMSE" in (out / "report.md").read_text()
    assert (out / "figure8_paths.png").stat().st_size > 20_000
    s = json.loads((out / "summary.json").read_text())
    assert s["envelope"]["methods"]["copa"]["trials"] == 6
    check_provenance(s, ["experiment", "figure8"])
    from experiments.store import ResultStore

    store = ResultStore(out)
    store.reload()  # reading needs no lock
    row = store.row("copa/eccentric/large")
    p = row["path"]  # the flown path at 10 Hz beside the reference, x-y in N
    assert p["t"].shape == (21,) and p["flown_N"].shape == (21, 2) and p["ref_N"].shape == (21, 2)
    assert abs(float(p["ref_N"][:, 0].max()) - float(p["flown_N"][:, 0].max())) < 1.0


def test_sim_fly_prints_summary_and_writes_plot(tmp_path):
    r = copa("sim", "fly", "--duration", "3", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr + r.stdout
    assert "tracking RMSE" in r.stdout
    assert (tmp_path / "demo.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "summary.json").read_text())["outcome"] == "success"


def test_bench_json_has_the_figures():
    r = copa("bench", "--json", "--steps", "2000", "--ipopt-steps", "3", "--skip", "ugv_link", "--samples", "20",
             "--tags-steps", "200", "--tags-repeats", "2", timeout=400)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ("mpc_step_ms", "ipopt_step_ms", "tag_detect_ms", "render_ms", "estimator_ms", "uav_loop_ms",
                "uav_frame_ms"):
        assert out[key]["p50"] > 0 and out[key]["p99"] >= out[key]["p50"], key
    assert out["mpc_step_ms"]["n"] >= 2000
    assert out["tag_detect_ms"]["n"] == out["render_ms"]["n"] == out["estimator_ms"]["n"] == 20
    assert out["tag_detect_frame"]["size_px"] == [640, 480] and 27 in out["tag_detect_frame"]["tags_found"]
    assert out["uav_loop_ms"]["n"] == 400 and out["uav_frame_ms"]["n"] >= 100  # 2 runs, 2 s of frames at 30 Hz
    runs = out["sim_realtime_factor_tags_runs"]
    assert len(runs) == 2 and all(r["outcome"] == "success" and r["setup_s"] > 0 for r in runs)
    # the figure is the fastest run's loop; with its setup the same run is slower
    assert out["sim_realtime_factor_tags"] == max(r["realtime_factor"] for r in runs)
    assert all(0 < r["realtime_factor_with_setup"] < r["realtime_factor"] for r in runs)
    assert out["sim_realtime_factor"] > 0
    assert out["machine"]["reference_loop_ms_start"] > 0 and out["machine"]["reference_loop_ms_end"] > 0
    assert out["closed_loop_tags_outcome"] == "success"
    assert out["predictor_ms"]["p50"] > 0


def test_bench_skips_the_new_sections():
    r = copa("bench", "--json", "--steps", "2000", "--skip", "ipopt,predictor,ugv_link,tag_detect,render,estimator,uav_loop",
             timeout=400)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert not set(out) & {"tag_detect_ms", "render_ms", "estimator_ms", "uav_loop_ms", "sim_realtime_factor_tags",
                           "ipopt_step_ms", "predictor_ms", "ugv_link_ms"}
    assert out["mpc_step_ms"]["n"] >= 2000
