"""argparse value types shared by every ``copa`` subcommand: a bad value is one line naming the
option and what was expected (argparse prints ``usage`` + ``error: argument --x: ...`` and exits
with code 2), never a traceback, never a silent run.

Use them for every option: ``p.add_argument("--duration", type=positive_float, metavar="S",
help="... (s, default: ...)")``. Numbers are finite (``inf``/``nan`` rejected); paths are checked
where the command starts, not deep inside it.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Callable


def _number(kind: type, text: str) -> float | int:
    try:
        value = kind(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, got {text!r}") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def bounded(kind: type = float, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
            hi_open: bool = False, name: str | None = None) -> Callable[[str], float | int]:
    """A type: a finite ``kind`` (float or int) within [lo, hi] (open ends with ``lo_open`` / ``hi_open``)."""

    def parse(text: str):
        v = _number(kind, text)
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise argparse.ArgumentTypeError(f"expected a value {'>' if lo_open else '>='} {lo}, got {text!r}")
        if hi is not None and (v > hi or (hi_open and v == hi)):
            raise argparse.ArgumentTypeError(f"expected a value {'<' if hi_open else '<='} {hi}, got {text!r}")
        return v

    parse.__name__ = name or f"{kind.__name__} in {'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"
    return parse


finite_float = bounded(float, name="finite number")
positive_float = bounded(float, 0.0, lo_open=True, name="positive number")
nonneg_float = bounded(float, 0.0, name="number >= 0")
positive_int = bounded(int, 1, name="integer >= 1")
nonneg_int = bounded(int, 0, name="integer >= 0")
fraction = bounded(float, 0.0, 1.0, name="number in [0, 1]")


def existing_file(text: str) -> Path:
    """A path to an existing regular file."""
    p = Path(text)
    if not p.exists():
        raise argparse.ArgumentTypeError(f"no such file: {text!r}")
    if not p.is_file():
        raise argparse.ArgumentTypeError(f"not a file: {text!r}")
    return p


def existing_dir(text: str) -> Path:
    """A path to an existing directory."""
    p = Path(text)
    if not p.is_dir():
        raise argparse.ArgumentTypeError(f"no such directory: {text!r}")
    return p


def output_file(text: str) -> Path:
    """A file to write: not a directory, and its parent exists or can be made."""
    p = Path(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"is a directory, expected a file: {text!r}")
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a file path, got an empty string")
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise argparse.ArgumentTypeError(f"{str(parent)!r} is not a directory")
            break
    return p


def output_dir(text: str) -> Path:
    """A directory to write into: not an existing file."""
    p = Path(text)
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a directory path, got an empty string")
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"exists and is not a directory: {text!r}")
    return p


def host_port(text: str, lowest_port: int = 1) -> tuple[str, int]:
    """HOST:PORT with a port in 1..65535."""
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    p = _number(int, port)
    if not lowest_port <= p <= 65535:
        raise argparse.ArgumentTypeError(f"port must be in {lowest_port}..65535, got {port!r}")
    return host, int(p)


def bind_host_port(text: str) -> tuple[str, int]:
    """HOST:PORT to bind, port 0 meaning any free port."""
    return host_port(text, lowest_port=0)


def key_chunk(text: str) -> str:
    """A fleet or robot id: one Zenoh key chunk (letters, digits, '_' and '-')."""
    from common.topics import check_id

    try:
        return check_id(text, "id")
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def zenoh_endpoint(text: str) -> str:
    """A Zenoh endpoint ``proto/host:port`` (e.g. ``tls/127.0.0.1:7447``)."""
    from common.security import parse_endpoint

    try:
        parse_endpoint(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return text


def identity(text: str) -> str:
    """A process identity ``role/id`` (``common.security.Identity``), returned as ``role/id``."""
    from common.security import Identity

    try:
        return Identity.parse(text).cn
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def config_file(text: str) -> Path:
    """A YAML config file as given, or under ``configs/`` (as ``common.config.resolve_config_path``)."""
    from common.config import CONFIG_DIR

    for p in (Path(text), CONFIG_DIR / text):
        if p.exists():
            if not p.is_file():
                raise argparse.ArgumentTypeError(f"not a file: {text!r}")
            return p
    raise argparse.ArgumentTypeError(f"no such file: {text!r} (looked here and in configs/)")


def bounded_text(max_length: int) -> Callable[[str], str]:
    """A type: text of at most ``max_length`` characters, printable."""

    def parse(text: str) -> str:
        if len(text) > max_length:
            raise argparse.ArgumentTypeError(f"at most {max_length} characters, got {len(text)}")
        if not text.isprintable():
            raise argparse.ArgumentTypeError("expected printable text")
        return text

    parse.__name__ = parse.__qualname__ = "bounded_text"
    return parse
