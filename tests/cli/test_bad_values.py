"""Walk the whole ``copa`` command line with bad values: every subcommand, every option.

For each option, bad values chosen by its kind (numbers: -1 / 0 / nan / inf / text, keeping the
ones its type rejects; input files: a missing path and a directory; directories: a missing path
and a file; output paths: the wrong kind of existing thing; choices: an unknown one; ids,
endpoints and identities: malformed ones). Each command line runs as ``copa`` runs
(``tests/cli/cli_driver.py``: ``experiments.cli.main(argv)`` in a process of its own, forked from
one that imported the CLI once, so ~300 runs take seconds; ``test_the_driver_is_the_real_cli``
checks a few against ``sys.executable -m experiments.cli``). Each must exit with code 2, name the
option, and print no traceback.

An option is classified by its argparse type (``KIND_OF_TYPE``) or action (flags take no value);
an option the walker cannot classify must be declared in ``DECLARED`` with its kind, so a new
untyped option fails ``test_every_option_is_classified`` until it is. The experiment commands are
validated by another helper in parallel: they are walked but marked xfail (``XFAIL_COMMANDS``,
not run) until the lead removes the entry at merge.
"""

from __future__ import annotations

import argparse
import atexit
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from common.config import REPO_ROOT
from experiments.cli import build_parser

pytestmark = pytest.mark.timeout(180)

CASE_TIMEOUT_S = 20.0  # a bad value that is accepted starts the command: killed after this
PARALLEL = 2

XFAIL_COMMANDS: dict[tuple[str, ...], str] = {}  # commands walked but not yet validated (none)

# argparse types (by __qualname__) -> kind
KIND_OF_TYPE = {
    "bounded.<locals>.parse": "number",
    "existing_file": "input_file",
    "config_file": "input_file",
    "existing_dir": "input_dir",
    "output_file": "output_file",
    "output_dir": "output_dir",
    "key_chunk": "id",
    "zenoh_endpoint": "endpoint",
    "identity": "identity",
    "_identity_spec": "identity",
    "host_port": "host_port",
    "bind_host_port": "bind_host_port",
    # experiments' own types (experiments/cliopts.py)
    "method_name": "method",
    "methods_list": "methods",
    "choice_list.<locals>.parse": "choice_list",
    "weights_file": "weights",
    "scheduler_address": "scheduler",
    "study_name": "study",
    "storage_url": "storage",
    "_bench_sections": "bench_sections",
    # common.telemetry's options (checked by TelemetryConfig's validators)
    "telemetry_connect": "rerun_url",
    "telemetry_rrd": "rrd_file",
    "telemetry_recording_id": "recording_id",
    "mavlink_connection": "mavlink_connection",
    "bounded_text": "text_256",
    "fault_spec": "fault_spec",  # copa demo --fault (experiments/demo.py)
}

# (command..., option) -> kind, for options the walker cannot classify from their type
# ("text": any string is a valid value, nothing to walk)
DECLARED: dict[tuple[str, ...], str] = {
    # checked when the command starts (against the config's profiles / the file system)
    ("predictor", "record-sim", "--profile"): "profile",
    ("predictor", "eval", "--log"): "input_file",
    ("predictor", "eval", "--model"): "input_file",
}

NUMBER_CANDIDATES = ["-1", "0", "nan", "inf", "text"]


def walk(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """(command path, parser) of every (sub)command."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from walk(sub, path + (name,))


def options(parser: argparse.ArgumentParser):
    for a in parser._actions:
        if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction, argparse._VersionAction)):
            continue
        yield a


def kind_of(cmd: tuple[str, ...], action: argparse.Action) -> str | None:
    key = (*cmd, action.option_strings[0] if action.option_strings else action.dest)
    if key in DECLARED:
        return DECLARED[key]
    if action.nargs == 0:  # store_true / store_false / count: no value to get wrong
        return "flag"
    if action.choices is not None:
        return "choice"
    if action.type is None:
        return None
    return KIND_OF_TYPE.get(getattr(action.type, "__qualname__", ""))


def bad_values(kind: str, action: argparse.Action, scratch: Path) -> list[str]:
    missing = str(scratch / "does-not-exist" / "x.yaml")
    a_dir, a_file = str(scratch), str(scratch / "a-file.txt")
    if kind == "number":
        out = []
        for v in NUMBER_CANDIDATES:
            try:
                action.type(v)
            except argparse.ArgumentTypeError:
                out.append(v)
        return out
    return {
        "flag": [], "text": [],
        "choice": ["bogus-choice"],
        "input_file": [missing, a_dir],
        "input_dir": [missing, a_file],
        "output_file": [a_dir],
        "output_dir": [a_file],
        "id": ["a/b", "a b"],
        "endpoint": ["nonsense", "tls/127.0.0.1:99999"],
        "identity": ["pilot:p1", "ugv"],
        "host_port": ["nohost", "h:0"],
        "bind_host_port": ["nohost", "h:70000"],
        "method": ["bogus-method"],
        "methods": ["copa,bogus-method", ""],
        "choice_list": ["bogus-choice", ""],
        "weights": [missing, "bogus-method=configs/mpc/copa.yaml"],
        "scheduler": ["nonsense", "tcp://127.0.0.1:0"],
        "study": ["a/b c"],
        "storage": ["ftp://nowhere/x"],
        "bench_sections": ["bogus-section"],
        "profile": ["bogus-profile"],
        "rerun_url": ["http://127.0.0.1:9876", "nonsense"],
        "rrd_file": [a_dir, str(scratch / "does-not-exist" / "x.rrd"), str(scratch / "x.txt")],
        "recording_id": ["has space"],
        "mavlink_connection": ["nonsense:x", "udpin:10.1.2.3:14540"],
        "text_256": ["x" * 300],
        "fault_spec": ["bogus-fault", "camera-drop:-1", "camera-drop:1:nan"],
    }[kind]


def valid_value(kind: str | None, action: argparse.Action, scratch: Path) -> str:
    """A value that passes the option's parsing (for required options beside the bad one)."""
    if kind == "choice":
        return str(list(action.choices)[0])
    return {
        "input_file": "configs/scenarios/random.yaml", "input_dir": str(scratch), "output_file": str(scratch / "o.out"),
        "output_dir": str(scratch / "out-dir"), "id": "x1", "endpoint": "tls/127.0.0.1:7447",
        "identity": "ugv:u1", "host_port": "127.0.0.1:1", "bind_host_port": "127.0.0.1:0", "number": "1",
        "rerun_url": "rerun+http://127.0.0.1:9876/proxy", "rrd_file": str(scratch / "o.rrd"), "recording_id": "r1",
    }.get(kind or "", "1")


SCRATCH = Path(tempfile.mkdtemp(prefix="copa-cli-bad-"))
(SCRATCH / "a-file.txt").write_text("not a directory\n")
atexit.register(shutil.rmtree, SCRATCH, ignore_errors=True)


def build_cases():
    """[(id, command, option, argv, xfail reason or None)] and the unclassified options."""
    cases, unclassified = [], []
    for cmd, parser in walk(build_parser()):
        opts = list(options(parser))
        kinds = {a: kind_of(cmd, a) for a in opts}
        xfail = XFAIL_COMMANDS.get(cmd)
        for a in opts:
            name = a.option_strings[0] if a.option_strings else a.dest
            if kinds[a] is None:
                unclassified.append((cmd, name, xfail))
                continue
            required = [(b, valid_value(kinds[b], b, SCRATCH)) for b in opts if b.required and b is not a]
            for bad in bad_values(kinds[a], a, SCRATCH):
                argv = list(cmd)
                for b, v in required:
                    argv += [b.option_strings[0], v]
                argv += [name, bad]
                label = bad.replace(str(SCRATCH), "<tmp>")  # ids equal in every pytest-xdist worker
                cases.append((f"{' '.join(cmd)} {name} {label}", cmd, name, argv, xfail))
    return cases, unclassified


CASES, UNCLASSIFIED = build_cases()


def test_every_option_is_classified():
    mine = [(c, o) for c, o, x in UNCLASSIFIED if x is None]
    assert not mine, f"options without a checked type: type them (common.cliargs) or declare them in DECLARED: {mine}"


@pytest.mark.parametrize("cmd, name", [(c, o) for c, o, x in UNCLASSIFIED if x is not None],
                         ids=lambda v: " ".join(v) if isinstance(v, tuple) else v)
def test_unclassified_options_of_the_experiment_commands(cmd, name):
    pytest.xfail(XFAIL_COMMANDS[cmd] + f" ({' '.join(cmd)} {name} has no checked type)")


@pytest.fixture(scope="module")
def results(copa_batch):
    return copa_batch({cid: argv for cid, _, _, argv, x in CASES if x is None}, CASE_TIMEOUT_S, PARALLEL)


def test_the_walk_covers_every_command_i_own():
    walked = {c for _, c, _, _, x in CASES if x is None}
    assert {("ugv",), ("sim", "ugv"), ("deploy", "certs"), ("predictor", "train"), ("predictor", "export"),
            ("predictor", "bench")} <= walked
    assert len([c for c in CASES if c[4] is None]) >= 80


@pytest.mark.parametrize("cid, cmd, name, argv, xfail", [
    pytest.param(*c, marks=pytest.mark.xfail(reason=c[4], run=False)) if c[4] else c for c in CASES
], ids=[c[0] for c in CASES])
def test_bad_value_is_one_line_naming_the_option_exit_2(results, cid, cmd, name, argv, xfail):
    res = results[cid]
    assert not res["timed_out"], f"{argv}: the bad value was accepted and the command ran"
    assert "Traceback" not in res["stderr"], res["stderr"]
    assert res["rc"] == 2, (argv, res)
    assert name in res["stderr"], res["stderr"]


def test_the_driver_is_the_real_cli(results):
    """A few cases through ``sys.executable -m experiments.cli``: same exit code and message."""
    picked = {}
    for cid, cmd, _, argv, x in CASES:
        if x is None and cmd not in picked:
            picked[cmd] = (cid, argv)
    for cid, argv in list(picked.values())[:3]:
        r = subprocess.run([sys.executable, "-m", "experiments.cli", *argv], capture_output=True, text=True,
                           cwd=REPO_ROOT, timeout=60)
        assert r.returncode == results[cid]["rc"] == 2
        assert r.stderr.strip().splitlines()[-1] == results[cid]["stderr"].strip().splitlines()[-1]
