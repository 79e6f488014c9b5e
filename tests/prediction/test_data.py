"""Log format, reader errors, preprocessing, windows, split, standardization."""

import numpy as np
import pytest

from uav_agent.prediction.config import LogConfig, PredictorConfig
from uav_agent.prediction.data import (
    LogFormatError, Standardizer, build_dataset, clip_range, make_windows, read_log, write_log,
)


def _write(tmp_path, text, name="log.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _good_rows(n=20, t0=0.0, dt=0.02):
    return "".join(f"{t0 + i * dt:.3f},1.0,0.1,0.01\n" for i in range(n))


def test_reader_accepts_extra_columns_and_comments(tmp_path):
    rows = "".join(f"{i * 0.02:.3f},1.0,0.1,0.01,{i}\n" for i in range(60))
    log = read_log(_write(tmp_path, "# a comment\nt,v_x,a_x,omega_z,left_ticks\n" + rows))
    assert log.frames == 60 and len(log.segments) == 1
    assert np.allclose(log.segments[0]["a_x"], 0.1)


@pytest.mark.parametrize(
    "body, expect",
    [
        ("t,v_x,a_x,omega_z\n" + _good_rows(5) + "0.100,1.0,abc,0.0\n", r":7: column 'a_x' is not a number"),
        ("t,v_x,a_x,omega_z\n" + _good_rows(5) + "0.100,1.0,0.0\n", r":7: 3 fields, header has 4"),
        ("t,v_x,a_x,omega_z\n" + _good_rows(5) + "0.100,nan,0.0,0.0\n", r":7: column 'v_x' is not finite"),
        ("t,v_x,a_x,omega_z\n" + _good_rows(5) + "0.060,1.0,0.0,0.0\n", r":7: time does not increase"),
        ("t,v_x,a_x,omega_z\n" + _good_rows(5) + "0.500,1.0,0.0,0.0\n", r":7: gap of 0.420 s"),
        ("t,v_x,omega_z\n" + _good_rows(5), r":1: header .* lacks required column\(s\) \['a_x'\]"),
        ("", r"empty file"),
        ("t,v_x,a_x,omega_z\n", r"no data rows"),
        ("t,v_x,a_x,omega_z\n" + _good_rows(20, dt=0.05), r"median row rate 20.0 Hz"),
    ],
)
def test_reader_rejects_malformed_with_line_numbers(tmp_path, body, expect):
    with pytest.raises(LogFormatError, match=expect):
        read_log(_write(tmp_path, body))


def test_reader_lists_every_bad_line(tmp_path):
    body = "t,v_x,a_x,omega_z\n" + _good_rows(3) + "x,1,1,1\n" + _good_rows(2, t0=0.1) + "0.2,1,1\n"
    with pytest.raises(LogFormatError) as err:
        read_log(_write(tmp_path, body))
    msg = str(err.value)
    assert "2 problem(s)" in msg and ":5:" in msg and ":8:" in msg


def test_gap_split_mode(tmp_path):
    body = "t,v_x,a_x,omega_z\n" + _good_rows(30) + _good_rows(30, t0=5.0)
    log = read_log(_write(tmp_path, body), LogConfig(on_gap="split"))
    assert len(log.segments) == 2 and log.gaps and log.gaps[0][0] == 32


def test_resampling_to_frame_rate(tmp_path):
    t = np.cumsum(np.full(200, 0.02) + np.random.default_rng(0).uniform(-0.004, 0.004, 200))
    p = write_log(tmp_path / "j.csv", {"t": t, "v_x": t, "a_x": 2 * t, "omega_z": 0 * t})
    seg = read_log(p).segments[0]
    assert np.allclose(np.diff(seg["t"]), 0.02)
    assert np.allclose(seg["a_x"], 2 * seg["t"], atol=1e-3)


def test_standardization_round_trip():
    y = np.random.default_rng(1).normal([0.3, -0.1], [1.5, 0.4], size=(500, 20, 2))
    s = Standardizer.fit(y)
    z = s.transform(y)
    assert np.allclose(z.reshape(-1, 2).mean(0), 0.0, atol=1e-9) and np.allclose(z.reshape(-1, 2).std(0), 1.0)
    assert np.allclose(s.inverse(z), y)
    assert np.allclose(Standardizer.from_dict(s.as_dict()).inverse(z), y)


def test_clip_range_widened_20_percent():
    lo, hi = clip_range((np.array([-1.0, 0.0]), np.array([3.0, 1.0])), 0.2)
    assert np.allclose(lo, [-1.8, -0.2]) and np.allclose(hi, [3.8, 1.2])


def test_windows_and_chronological_split(sim_log_path):
    cfg = PredictorConfig()
    log = read_log(sim_log_path)
    w = make_windows(log, cfg)
    assert w.x.shape[1:] == (25, 2) and w.y.shape[1:] == (20, 2)
    # input = raw estimator output, targets = zero-phase filtered at frames i + 5 k
    seg = log.segments[0]
    i = 24
    assert np.allclose(w.x[0, :, 0], seg["a_x"][0:25])
    assert w.t_s[0] == pytest.approx(seg["t"][i])
    ds = build_dataset(log, cfg)
    n = log.frames
    assert ds.train.t_s.max() < ds.val.t_s.min() <= ds.val.t_s.max() < ds.test.t_s.min()
    # a window's span lies inside its split: last target of train before the val range starts
    assert ds.train.t_s.max() + 2.0 <= seg["t"][int(round(0.8 * n))] + 1e-9
    assert np.allclose(ds.standardizer.mean, ds.standardizer.mean)  # fitted, finite
    assert np.all(ds.train_range[0] < ds.train_range[1])
