"""Shared helpers of the telemetry tests: the synthetic session module, reading .rrd files back."""

from __future__ import annotations

import collections
import importlib.util
import os
import sys
import tempfile
from pathlib import Path

import pytest

os.environ.setdefault("RERUN_ANALYTICS", "0")

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
SYNTHETIC = HERE / "synthetic.py"


def _load_synthetic():
    spec = importlib.util.spec_from_file_location("telemetry_synthetic", SYNTHETIC)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="session")
def synthetic():
    return _load_synthetic()


@pytest.fixture
def tmp_path():
    """A private temporary folder (pytest's shared /tmp/pytest-of-<user> keeps only the last
    three sessions' folders, so a concurrent session of another checkout may delete ours)."""
    with tempfile.TemporaryDirectory(prefix="copa-telemetry-") as d:
        yield Path(d)


@pytest.fixture(scope="module")
def module_tmp_path():
    with tempfile.TemporaryDirectory(prefix="copa-telemetry-") as d:
        yield Path(d)


@pytest.fixture
def clean_env(monkeypatch):
    """No shared recording id / time origin from the environment."""
    from common.telemetry import ENV_RECORDING_ID, ENV_TIME_ORIGIN

    monkeypatch.delenv(ENV_RECORDING_ID, raising=False)
    monkeypatch.delenv(ENV_TIME_ORIGIN, raising=False)


def _subprocess_env(extra: dict | None = None) -> dict:
    env = dict(os.environ, PYTHONPATH=str(REPO), RERUN_ANALYTICS="0")
    env.update(extra or {})
    return env


@pytest.fixture
def subprocess_env():
    """env(extra) -> the environment for a subprocess that imports this tree."""
    return _subprocess_env


@pytest.fixture
def synthetic_cmd():
    """cmd(node, *args) -> argv that runs the synthetic session of one node as a process."""
    return lambda node, *args: [sys.executable, str(SYNTHETIC), "--node", node, *map(str, args)]


class RrdContents:
    """What an .rrd holds: temporal rows and component columns per entity, static entities,
    the stores; ``column(entity, component)`` gives the temporal values and their 't' (s)."""

    def __init__(self, path: Path):
        from rerun.chunk import RrdReader

        reader = RrdReader(str(path))
        self.recordings = reader.recordings()
        self.blueprints = reader.blueprints()
        self.rows: collections.Counter = collections.Counter()
        self.components: dict[str, set[str]] = collections.defaultdict(set)
        self.static: dict[str, set[str]] = collections.defaultdict(set)
        self._chunks = collections.defaultdict(list)
        for ch in reader.stream():
            path_ = ch.entity_path.lstrip("/")
            names = [n for n in ch.to_record_batch().schema.names if ":" in n and not n.startswith("rerun.")]
            if ch.is_static:
                self.static[path_].update(names)
            else:
                self.rows[path_] += ch.num_rows
                self.components[path_].update(names)
                self._chunks[path_].append(ch)

    def entities(self) -> set[str]:
        return set(self.rows) | set(self.static)

    def column(self, entity: str, component: str) -> tuple[list[float], list]:
        """(t in s, values) of one component, sorted by t (rows where it is null dropped)."""
        out = []
        for ch in self._chunks[entity]:
            rb = ch.to_record_batch()
            names = rb.schema.names
            if component not in names:
                continue
            ts = rb.column(names.index("t")).to_pylist()
            vals = rb.column(names.index(component)).to_pylist()
            out += [(t, v) for t, v in zip(ts, vals) if v is not None and t is not None]
        out.sort(key=lambda tv: tv[0])
        return [_seconds(t) for t, _ in out], [v for _, v in out]


def _seconds(t) -> float:
    if hasattr(t, "total_seconds"):
        return t.total_seconds()
    return float(t) * 1e-9  # duration in ns


@pytest.fixture
def read_rrd():
    return RrdContents
