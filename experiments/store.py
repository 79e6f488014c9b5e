"""Finished trials on disk, written as each one ends, so an interrupted run keeps them.

A run's ``--out`` folder (or a tuning study's folder) holds:

- ``trials.jsonl``: one line per finished job, appended and flushed (fsync) as it arrives:
  ``{"key": "copa/0003", "job": "<sha256 of the job>", "row": {...}}``. ``row`` is the trial's
  row without its arrays (floats as JSON numbers; NaN as ``NaN``). A later line for the same key
  replaces an earlier one; a last line cut short by a crash is ignored.
- ``arrays/<key>.npz``: the row's numpy arrays (e.g. ``uv`` for the image scatter; a dict of
  arrays such as ``series`` is stored as ``series/<name>``), written (atomically: temp + rename)
  before its line, so a line never names missing arrays.
- ``run.json``: the command line and options the run was started with (for ``--resume``).
- ``.lock``: held (flock) while a command writes the folder, so two runs cannot mix.

``--resume`` reuses a stored row when its key and its job's fingerprint (the job's fields, the
function, and the contents of the config files it names) match a job of the new run; everything
else runs again. So a resumed run ends with the same rows as an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import json
import math
import os
import shutil
from pathlib import Path
from typing import Any, Callable, Iterable

from experiments.interrupt import critical

TRIALS_FILE = "trials.jsonl"
ARRAYS_DIR = "arrays"
RUN_FILE = "run.json"
LOCK_FILE = ".lock"


class OutError(ValueError):
    """``--out`` cannot be used as asked (one line for the user; exit code 2)."""


def _is_array(v) -> bool:
    return type(v).__module__ == "numpy" and type(v).__name__ == "ndarray"  # not numpy scalars


def _plain(v):
    """JSON-able copy: numpy scalars to Python, tuples to lists."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if type(v).__module__ == "numpy" and hasattr(v, "item"):
        return v.item()
    if isinstance(v, Path):
        return str(v)
    return v


def split_row(row: dict) -> tuple[dict, dict]:
    """(scalars, arrays): numpy arrays and dicts of arrays go to ``arrays`` ('name' / 'name/sub')."""
    scalars, arrays = {}, {}
    for k, v in row.items():
        if _is_array(v):
            arrays[k] = v
        elif isinstance(v, dict) and v and all(_is_array(x) for x in v.values()):
            for sub, x in v.items():
                arrays[f"{k}/{sub}"] = x
        else:
            scalars[k] = _plain(v)
    return scalars, arrays


def join_row(scalars: dict, arrays: dict) -> dict:
    row = dict(scalars)
    for name, a in arrays.items():
        if "/" in name:
            top, sub = name.split("/", 1)
            row.setdefault(top, {})[sub] = a
        else:
            row[name] = a
    return row


def file_digest(path: str | Path | None) -> str | None:
    """sha256 of a config file (resolved like ``common.config.load_config``), None if not found."""
    if path is None:
        return None
    from common.config import ConfigError, resolve_config_path

    try:
        p = resolve_config_path(path)
    except ConfigError:
        return None
    return hashlib.sha256(p.read_bytes()).hexdigest()


def job_fingerprint(fn: Callable, job: Any, files: Iterable[str | Path | None] = ()) -> str:
    """sha256 over the function's name, the job's fields and the named files' contents."""
    fields = dataclasses.asdict(job) if dataclasses.is_dataclass(job) else job
    blob = json.dumps({"fn": f"{fn.__module__}.{fn.__qualname__}", "job": _plain(fields),
                       "files": [file_digest(f) for f in files]}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def _safe_name(key: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in key.replace("/", "__"))


class ResultStore:
    """The finished rows of one folder (see the module docstring)."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self._index: dict[str, tuple[str, dict]] = {}  # key -> (fingerprint, scalars)
        self._fh = None
        self._lock = None
        self.ignored_lines = 0

    # -- set-up --------------------------------------------------------------------------------
    def open(self) -> "ResultStore":
        """Create the folder, take its lock (OutError if held) and read what is there."""
        self.folder.mkdir(parents=True, exist_ok=True)
        self._lock = open(self.folder / LOCK_FILE, "w")
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._lock.close()
            self._lock = None
            raise OutError(f"another copa command is writing {self.folder} (its {LOCK_FILE} is locked)") from None
        self.reload()
        return self

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        if self._lock is not None:
            self._lock.close()  # releases the flock
            self._lock = None

    def __enter__(self) -> "ResultStore":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def reload(self) -> None:
        """(Re)read the stored rows (no lock needed to read)."""
        self._index.clear()
        path = self.folder / TRIALS_FILE
        if not path.exists():
            return
        for line in path.read_text().splitlines():
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                self._index[str(rec["key"])] = (str(rec["job"]), dict(rec["row"]))
            except (ValueError, KeyError, TypeError):
                self.ignored_lines += 1  # a line cut short by a crash: that trial runs again

    # -- queries -------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._index)

    def keys(self) -> list[str]:
        return list(self._index)

    def finished(self, key: str, fingerprint: str) -> bool:
        rec = self._index.get(key)
        return rec is not None and rec[0] == fingerprint

    def scalars(self, key: str) -> dict:
        return dict(self._index[key][1])

    def row(self, key: str) -> dict:
        """The stored row with its arrays."""
        import numpy as np

        scalars = self._index[key][1]
        p = self.folder / ARRAYS_DIR / f"{_safe_name(key)}.npz"
        arrays = {}
        if scalars.get("_arrays"):
            with np.load(p, allow_pickle=False) as z:
                arrays = {name: z[name] for name in z.files}
        return join_row({k: v for k, v in scalars.items() if k != "_arrays"}, arrays)

    # -- writing -------------------------------------------------------------------------------
    def add(self, key: str, fingerprint: str, row: dict) -> None:
        """Store a finished row: arrays first (atomic), then its line (appended, flushed, fsynced)."""
        import numpy as np

        scalars, arrays = split_row(row)
        if arrays:
            d = self.folder / ARRAYS_DIR
            d.mkdir(exist_ok=True)
            final = d / f"{_safe_name(key)}.npz"
            tmp = d / f".{final.name}.tmp"
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
            os.replace(tmp, final)
            scalars["_arrays"] = sorted(arrays)
        line = json.dumps({"key": key, "job": fingerprint, "row": scalars}, allow_nan=True) + "\n"
        with critical():
            if self._fh is None:
                self._fh = open(self.folder / TRIALS_FILE, "a", encoding="utf-8")
            self._fh.write(line)
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._index[key] = (fingerprint, scalars)

    def clear(self) -> None:
        """Forget every stored trial (``--force``)."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        (self.folder / TRIALS_FILE).unlink(missing_ok=True)
        shutil.rmtree(self.folder / ARRAYS_DIR, ignore_errors=True)
        self._index.clear()


def has_results(folder: Path, outputs: Iterable[str] = ()) -> bool:
    """Whether ``folder`` holds trials or any of ``outputs`` (a previous run's summary, report;
    ``run.json`` alone, from a run that stopped before its first trial, does not count)."""
    folder = Path(folder)
    if not folder.is_dir():
        return False
    t = folder / TRIALS_FILE
    if t.exists() and t.stat().st_size > 0:
        return True
    return any((folder / name).exists() for name in outputs)


def stored_count(folder: Path) -> int:
    """Lines in ``folder``'s trials file (0 if none)."""
    p = Path(folder) / TRIALS_FILE
    try:
        return sum(1 for line in p.read_text().splitlines() if line.strip())
    except OSError:
        return 0


def write_run_file(folder: Path, argv: list[str], options: dict) -> None:
    data = {"argv": list(argv), "options": _plain(options)}
    tmp = Path(folder) / f".{RUN_FILE}.tmp"
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    os.replace(tmp, Path(folder) / RUN_FILE)


def read_run_file(folder: Path) -> dict | None:
    try:
        return json.loads((Path(folder) / RUN_FILE).read_text())
    except (OSError, ValueError):
        return None


def option_changes(old: dict, new: dict) -> list[str]:
    """'name: old -> new' for every option that differs (for the --resume message)."""
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), _plain(new.get(k))
        if isinstance(a, float) and isinstance(b, float) and (a == b or (math.isnan(a) and math.isnan(b))):
            continue
        if a != b:
            out.append(f"{k}: {a!r} -> {b!r}")
    return out
