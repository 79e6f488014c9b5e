"""The robot's packages stand alone: ``common/``, ``uav_agent/``, ``ugv_agent/`` import nothing
from ``sim/`` or ``experiments/`` (anywhere, not only at module level), ``common/`` imports no
agent, and none of them imports an optional extra (the simulator's or training's third-party
modules) at module level except the training-only modules. A subprocess then proves it at run
time: with those modules made unimportable it imports every robot module, runs the shipped TCN
from its deployment file and the agents' command lines."""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from common.config import REPO_ROOT

ROBOT_PACKAGES = ("common", "uav_agent", "ugv_agent")
SIM_SIDE = ("sim", "experiments")
EXTRAS = ("torch", "rotorpy", "matplotlib", "rich", "optuna", "dask", "distributed")
# modules that exist for training only (``copa predictor train``, the [train] extra): torch at the top
TRAIN_ONLY = {"uav_agent/prediction/train.py", "uav_agent/prediction/network.py"}


def robot_modules() -> list[Path]:
    return sorted(p for pkg in ROBOT_PACKAGES for p in (REPO_ROOT / pkg).rglob("*.py"))


def imported_roots(tree: ast.AST, top_level_only: bool) -> list[tuple[str, int]]:
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    out = []
    for node in nodes:
        if isinstance(node, ast.Import):
            out += [(a.name.split(".")[0], node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.module.split(".")[0], node.lineno))
    return out


def test_the_robot_packages_import_nothing_of_the_simulator_or_the_experiments():
    bad = []
    for path in robot_modules():
        rel = path.relative_to(REPO_ROOT).as_posix()
        tree = ast.parse(path.read_text(encoding="utf-8"), rel)
        for root, line in imported_roots(tree, top_level_only=False):
            if root in SIM_SIDE:
                bad.append(f"{rel}:{line} imports {root}")
            if rel.startswith("common/") and root in ("uav_agent", "ugv_agent"):
                bad.append(f"{rel}:{line} (common) imports {root}")
        if rel not in TRAIN_ONLY:
            bad += [f"{rel}:{line} imports {root} at module level" for root, line in imported_roots(tree, True)
                    if root in EXTRAS]
    assert not bad, "\n".join(bad)


def test_the_checker_sees_imports_inside_functions():
    tree = ast.parse("def f():\n    from sim.ugv import UGVPlant\n")
    assert ("sim", 2) in imported_roots(tree, top_level_only=False)
    assert imported_roots(tree, top_level_only=True) == []


_BLOCKER = textwrap.dedent("""
    import importlib.abc, sys
    BLOCKED = set({blocked!r})
    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ModuleNotFoundError(f"No module named {{name!r}} (blocked: not in a robot install)", name=name)
            return None
    sys.meta_path.insert(0, Block())
""")


def run_blocked(code: str, blocked=EXTRAS + SIM_SIDE) -> subprocess.CompletedProcess:
    script = _BLOCKER.format(blocked=tuple(blocked)) + textwrap.dedent(code)
    return subprocess.run([sys.executable, "-c", script], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)


def test_every_robot_module_imports_without_the_extras_and_the_shipped_tcn_runs_on_numpy():
    modules = [p.relative_to(REPO_ROOT).with_suffix("").as_posix().replace("/", ".") for p in robot_modules()
               if p.relative_to(REPO_ROOT).as_posix() not in TRAIN_ONLY]
    modules = [m[: -len(".__init__")] if m.endswith(".__init__") else m for m in modules]
    r = run_blocked(f"""
        import importlib
        for name in {modules!r}:
            importlib.import_module(name)
        import numpy as np
        from common.interfaces import UGVMotion
        from uav_agent.prediction.factory import PredictorChoice
        pred = PredictorChoice(kind="tcn").build()
        hist = tuple(UGVMotion(0.02 * i, 1.0, 0.5 * (i > 20), 0.2) for i in range(50))
        psi = pred.predict(hist, 1.0)
        assert psi.shape == (20, 6) and np.isfinite(psi).all() and pred.inferences >= 1
        print("ok", len({modules!r}))
    """)
    assert r.returncode == 0 and r.stdout.startswith("ok"), r.stderr[-3000:]


@pytest.mark.parametrize("argv", [["--help"], ["ugv", "--help"], ["predictor", "--help"]])
def test_the_copa_command_line_works_on_a_robot_install(argv):
    r = run_blocked(f"""
        import sys
        from experiments.cli import main
        sys.argv = ["copa"] + {argv!r}
        try:
            main(sys.argv[1:])
        except SystemExit as e:
            sys.exit(e.code)
    """, blocked=EXTRAS)
    assert r.returncode == 0 and "usage: copa" in r.stdout, r.stderr[-3000:]


def test_a_simulator_command_on_a_robot_install_names_the_missing_extra():
    r = run_blocked("""
        import sys
        from experiments.cli import main
        sys.exit(main(["sim", "fly", "--duration", "1"]))
    """, blocked=EXTRAS)
    assert r.returncode == 2, r.stderr[-3000:]
    assert "needs the [sim] extra" in r.stderr and "Traceback" not in r.stderr
