"""The shared argparse value types: bad values are one argparse error (exit 2), good ones parse."""

import argparse
import math

import pytest

from common.cliargs import (
    bounded, existing_file, finite_float, host_port, nonneg_int, output_dir, output_file, positive_float, positive_int,
)
from common.config import ConfigError, StrictModel, parse_config, with_overrides


@pytest.mark.parametrize("parse,bad", [
    (finite_float, ["inf", "-inf", "nan", "abc", ""]),
    (positive_float, ["0", "-1", "inf", "nan"]),
    (positive_int, ["0", "-3", "1.5", "x"]),
    (nonneg_int, ["-1", "2.0"]),
    (bounded(float, 0.0, 1.0), ["1.5", "-0.1"]),
])
def test_bad_numbers_are_rejected(parse, bad):
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError):
            parse(text)


def test_good_numbers_parse():
    assert positive_float("2.5") == 2.5 and positive_int("3") == 3 and nonneg_int("0") == 0
    assert bounded(float, 0.0, 1.0, hi_open=True)("0.999") == pytest.approx(0.999)
    with pytest.raises(argparse.ArgumentTypeError):
        bounded(float, 0.0, 1.0, hi_open=True)("1")


def test_paths(tmp_path):
    f = tmp_path / "a.txt"
    f.write_text("x")
    assert existing_file(str(f)) == f
    for bad in (str(tmp_path / "missing"), str(tmp_path)):
        with pytest.raises(argparse.ArgumentTypeError):
            existing_file(bad)
    with pytest.raises(argparse.ArgumentTypeError, match="is a directory"):
        output_file(str(tmp_path))
    with pytest.raises(argparse.ArgumentTypeError, match="not a directory"):
        output_file(str(f / "below_a_file.json"))
    with pytest.raises(argparse.ArgumentTypeError, match="not a directory"):
        output_dir(str(f))
    assert output_dir(str(tmp_path / "new")) == tmp_path / "new"


def test_host_port():
    assert host_port("127.0.0.1:14540") == ("127.0.0.1", 14540)
    for bad in ("127.0.0.1", ":80", "h:0", "h:70000", "h:x"):
        with pytest.raises(argparse.ArgumentTypeError):
            host_port(bad)


def test_an_argparse_parser_exits_2_with_one_line_naming_the_option(capsys):
    p = argparse.ArgumentParser(prog="x")
    p.add_argument("--duration", type=positive_float)
    with pytest.raises(SystemExit) as e:
        p.parse_args(["--duration", "nan"])
    assert e.value.code == 2
    assert "argument --duration" in capsys.readouterr().err


class _M(StrictModel):
    x: float = 1.0


def test_configs_reject_inf_and_nan_and_overrides_are_validated():
    for bad in (math.inf, math.nan, ".inf"):
        with pytest.raises(ConfigError, match="'x'"):
            parse_config({"x": bad}, _M)
    m = parse_config({"x": 2.0}, _M)
    assert with_overrides(m, x=3.0).x == 3.0
    with pytest.raises(ConfigError, match="'x'"):
        with_overrides(m, x=math.inf)
