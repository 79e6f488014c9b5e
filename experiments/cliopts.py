"""Options shared by the experiment commands, each with a validating type (``common.cliargs``):
a bad value is one line naming the option, exit code 2.

- ``--workers N`` (local processes) or ``--scheduler tcp://HOST:PORT`` (a Dask cluster), not both;
- ``--out DIR`` with ``--force`` (start over) or ``--resume`` (continue), not both;
- ``--vehicle``, ``--sim-config``, ``--scenario``: YAML files as given or under ``configs/``;
- ``--weights [METHOD=]FILE`` (repeatable): an MPC config file (``configs/mpc/*.yaml`` format, e.g.
  a tuning study's ``best.yaml``) for a method; without ``METHOD=`` it applies to the method the
  file names (its ``method:`` field).
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass
from pathlib import Path

from common.cliargs import bounded, output_dir

ALL_METHODS = "copa,coni,coni-poi,coni-pid"
MAX_WORKERS = 4096
trial_count = bounded(int, 1, 1_000_000, name="integer in [1, 1000000]")
seed_value = bounded(int, 0, 2**63 - 1, name="integer >= 0")
duration_s = bounded(float, 0.0, 86_400.0, lo_open=True, name="number in (0, 86400]")
worker_count = bounded(int, 1, MAX_WORKERS, name=f"integer in [1, {MAX_WORKERS}]")
window_s = bounded(float, 0.0, 3600.0, lo_open=True, name="number in (0, 3600]")

_SCHEDULER = re.compile(r"^(tcp|tls)://(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$")


def scheduler_address(text: str) -> str:
    """``tcp://HOST:PORT`` (or ``tls://``), port 1..65535; ``HOST:PORT`` alone means tcp."""
    s = text.strip()
    if "://" not in s:
        s = "tcp://" + s
    m = _SCHEDULER.match(s)
    if not m or not 1 <= int(m.group(3)) <= 65535:
        raise argparse.ArgumentTypeError(f"expected a Dask scheduler address tcp://HOST:PORT, got {text!r}")
    return s


def config_file(text: str) -> str:
    """A YAML file as given or under ``configs/`` (checked now; the name is kept as given, so a
    cluster's workers resolve it against their own ``configs/``)."""
    from common.config import ConfigError, resolve_config_path

    if not text.strip():
        raise argparse.ArgumentTypeError("expected a file, got an empty string")
    try:
        p = resolve_config_path(text)
    except ConfigError:
        raise argparse.ArgumentTypeError(f"no such file (as given or under configs/): {text!r}") from None
    if not p.is_file():
        raise argparse.ArgumentTypeError(f"not a file: {text!r}")
    return text


def methods_list(text: str) -> list[str]:
    """Comma-separated method names, each once."""
    from uav_agent.control.controllers import METHODS

    names = [m.strip() for m in text.split(",") if m.strip()]
    bad = [m for m in names if m not in METHODS]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown method(s) {bad}; choose from {list(METHODS)}")
    if not names:
        raise argparse.ArgumentTypeError(f"expected one or more of {list(METHODS)}")
    if len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"a method is named twice in {text!r}")
    return names


def choice_list(choices, what: str):
    """A type: comma-separated names from ``choices``, each once, in the order given."""

    def parse(text: str) -> list[str]:
        names = [c.strip() for c in text.split(",") if c.strip()]
        bad = [c for c in names if c not in choices]
        if bad:
            raise argparse.ArgumentTypeError(f"unknown {what}(s) {bad}; choose from {list(choices)}")
        if not names:
            raise argparse.ArgumentTypeError(f"expected one or more of {list(choices)}")
        if len(set(names)) != len(names):
            raise argparse.ArgumentTypeError(f"a {what} is named twice in {text!r}")
        return names

    parse.__name__ = f"comma-separated {what}s"
    return parse


def method_name(text: str) -> str:
    from uav_agent.control.controllers import METHODS

    if text not in METHODS:
        raise argparse.ArgumentTypeError(f"unknown method {text!r}; choose from {list(METHODS)}")
    return text


@dataclass(frozen=True)
class WeightsFile:
    """A ``--weights`` value: the method it is for (None: the file's own), the file, its config."""

    method: str | None
    path: Path
    cfg: object  # uav_agent.control.config.MPCConfig


def weights_file(text: str) -> WeightsFile:
    """``[METHOD=]FILE``: an MPC config YAML, validated now."""
    from common.config import ConfigError, load_config
    from uav_agent.control.config import MPCConfig
    from uav_agent.control.controllers import METHODS

    method, sep, path = text.partition("=")
    if not sep:
        method, path = None, text
    elif method not in METHODS:
        raise argparse.ArgumentTypeError(f"unknown method {method!r} in {text!r}; choose from {list(METHODS)}")
    p = Path(path)
    if not p.is_file():
        raise argparse.ArgumentTypeError(f"{'no such file' if not p.exists() else 'not a file'}: {path!r}")
    try:
        cfg = load_config(p, MPCConfig)
    except ConfigError as err:
        raise argparse.ArgumentTypeError(" ".join(str(err).split())) from None
    if method is not None and cfg.method != method:
        raise argparse.ArgumentTypeError(f"{path} is a {cfg.method!r} config, not {method!r}")
    return WeightsFile(method or cfg.method, p, cfg)


class UsageError(ValueError):
    """Options that are valid one by one but not together (one line for the user; exit code 2)."""


def weights_by_method(specs: list[WeightsFile] | None, methods: list[str]) -> dict[str, dict]:
    """{method: MPCConfig dump} from the ``--weights`` values; UsageError if a method has two
    files or is not among ``methods``."""
    out: dict[str, dict] = {}
    for w in specs or []:
        if w.method in out:
            raise UsageError(f"--weights: two files for {w.method!r}")
        if w.method not in methods:
            raise UsageError(f"--weights: {w.path} is for {w.method!r}, which this run does not fly ({','.join(methods)})")
        out[w.method] = w.cfg.model_dump(mode="json")
    return out


# ---------------------------------------------------------------------------------------------
# option groups
# ---------------------------------------------------------------------------------------------


def add_executor_options(p: argparse.ArgumentParser) -> None:
    from experiments.runner import default_workers

    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=worker_count, default=None, metavar="N",
                   help=f"local trial processes (count, default: all cores = {default_workers()})")
    g.add_argument("--scheduler", type=scheduler_address, default=None, metavar="tcp://HOST:PORT",
                   help="run the trials on this Dask scheduler's workers instead (default: none, local processes; "
                        "see deploy/README.md)")


def add_out_options(p: argparse.ArgumentParser, what: str = "results") -> None:
    p.add_argument("--out", type=output_dir, required=True, metavar="DIR",
                   help=f"output folder for the {what}, written as each trial finishes (required)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true",
                   help="continue an interrupted run in --out: finished trials are kept (default: off)")
    g.add_argument("--force", action="store_true",
                   help="start over in an --out that holds results: its stored trials are removed (default: off)")


def add_ugv_motion_option(p: argparse.ArgumentParser, default: str | None = None) -> None:
    p.add_argument("--ugv-motion", choices=("truth", "odometry"), default=default, dest="ugv_motion",
                   help="what the UGV-motion messages carry: truth (+ noise) or the UGV agent's odometry on the "
                        "simulated encoders" + (f" (default: {default})" if default else " (default: configs/sim.yaml's)"))


def add_perception_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--perception", choices=("truth", "tags"), default="truth",
                   help="where the controller's relative state comes from: truth (the measurement model: truth + "
                        "noise and latency, the paper's comparison setting) or tags (rendered camera frames, the "
                        "AprilTag-bundle detector and the relative-state estimator, as on the robot) (default: truth)")


def add_sim_options(p: argparse.ArgumentParser, predictor: bool = True, ugv_motion_default: str | None = None) -> None:
    p.add_argument("--vehicle", type=config_file, default="vehicle.yaml", metavar="FILE",
                   help="vehicle config YAML (default: configs/vehicle.yaml)")
    p.add_argument("--sim-config", type=config_file, default="sim.yaml", metavar="FILE",
                   help="simulator config YAML (default: configs/sim.yaml)")
    if predictor:
        p.add_argument("--predictor", choices=("zoh", "tcn"), default="zoh",
                       help="target-motion predictor of the MPC (default: zoh, as the paper's comparison)")
    add_ugv_motion_option(p, ugv_motion_default)


def add_duration_option(p: argparse.ArgumentParser, what: str = "trial") -> None:
    p.add_argument("--duration", type=duration_s, default=None, metavar="S",
                   help=f"override the {what} duration (s, in (0, 86400]; default: the scenario's)")


def add_weights_option(p: argparse.ArgumentParser, several: bool = True, help: str | None = None) -> None:
    p.add_argument("--weights", type=weights_file, action="append", default=None, metavar="[METHOD=]FILE",
                   help=help or ("MPC config YAML for a method (e.g. a tuning study's best.yaml); without METHOD= it is "
                                 "for the method its 'method:' field names"
                                 + ("; repeat for several methods" if several else "")
                                 + " (default: configs/mpc/<method>.yaml)"))
