"""Every option of the experiment commands is validated: a bad value is one ``error:`` line naming
the option, exit code 2; every option's help gives its default (or says it is required); a bad
config file is one line too, never a traceback."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from experiments.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]
MY_COMMANDS = (("demo",), ("bench",), ("experiment", "compare"), ("experiment", "figure8"), ("experiment", "ablation"),
               ("experiment", "tune"))

BAD = [
    (["experiment", "compare", "--trials", "-3"], "--trials"),
    (["experiment", "compare", "--trials", "x"], "--trials"),
    (["experiment", "compare", "--duration", "0"], "--duration"),
    (["experiment", "compare", "--duration", "nan"], "--duration"),
    (["experiment", "compare", "--duration", "inf"], "--duration"),
    (["experiment", "compare", "--workers", "0"], "--workers"),
    (["experiment", "compare", "--seed", "1.5"], "--seed"),
    (["experiment", "compare", "--seed", "-1"], "--seed"),
    (["experiment", "compare", "--scenario", "missing.yaml"], "--scenario"),
    (["experiment", "compare", "--vehicle", "scenarios"], "--vehicle"),
    (["experiment", "compare", "--methods", "copa,bogus"], "--methods"),
    (["experiment", "compare", "--methods", "copa,copa"], "--methods"),
    (["experiment", "compare", "--scheduler", "http://x"], "--scheduler"),
    (["experiment", "compare", "--scheduler", "tcp://127.0.0.1:70000"], "--scheduler"),
    (["experiment", "compare", "--weights", "missing.yaml"], "--weights"),
    (["experiment", "compare", "--weights", "bogus=configs/mpc/copa.yaml"], "--weights"),
    (["experiment", "compare", "--resume", "--force"], "--force"),
    (["experiment", "compare", "--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"], "--scheduler"),
    (["experiment", "figure8", "--duration", "-1"], "--duration"),
    (["experiment", "ablation", "--trials", "0"], "--trials"),
    (["experiment", "ablation", "--error-window", "0"], "--error-window"),
    (["experiment", "ablation", "--model", "missing.npz"], "--model"),
    (["experiment", "tune", "--method", "bogus"], "--method"),
    (["experiment", "tune", "--method", "copa", "--trials", "0"], "--trials"),
    (["experiment", "tune", "--method", "copa", "--scenarios", "0"], "--scenarios"),
    (["experiment", "tune", "--method", "copa", "--study", "a b"], "--study"),
    (["experiment", "tune", "--method", "copa", "--storage", "study.db"], "--storage"),
    (["experiment", "tune", "--method", "copa", "--parallel-trials", "0"], "--parallel-trials"),
    (["bench", "--steps", "10"], "--steps"),
    (["bench", "--ipopt-steps", "0"], "--ipopt-steps"),
    (["bench", "--skip", "nope"], "--skip"),
    (["demo", "--method", "bogus"], "--method"),
    (["demo", "--duration", "0"], "--duration"),
]


@pytest.mark.parametrize("argv,option", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_values_are_one_line_naming_the_option(argv, option, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    needs_out = argv[0] == "experiment" and "--out" not in argv
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(argv + (["--out", str(tmp_path / "o")] if needs_out else []))
    assert exc.value.code == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "error:" in line]
    assert len(err) == 1 and option in err[0], err


def test_every_option_says_its_default_or_that_it_is_required():
    parser = build_parser()
    for path in MY_COMMANDS:
        p = parser
        for name in path:
            p = next(a for a in p._actions if a.__class__.__name__ == "_SubParsersAction").choices[name]
        for action in p._actions:
            if action.dest == "help":
                continue
            text = action.help or ""
            assert "default" in text or "required" in text, f"{' '.join(path)} {action.option_strings}: {text!r}"


def test_a_bad_config_file_is_one_line(tmp_path):
    bad = tmp_path / "vehicle.yaml"
    bad.write_text("quadrotor:\n  mass_kg: .inf\n")
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "experiments.cli", "experiment", "compare", "--trials", "1",
                        "--vehicle", str(bad), "--out", str(tmp_path / "o")], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "quadrotor.mass_kg" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o" / "trials.jsonl").exists()
