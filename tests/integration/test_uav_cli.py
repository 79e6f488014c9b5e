"""``copa uav`` as a subprocess: bad input ends in one clear line and a non-zero exit, and the agent
against the simulated vehicle's PX4 offboard rules.

Bad input (each run bounded by ``RUN_TIMEOUT_S``; every run opens a real Zenoh session with TLS
from a test PKI before it fails):

- a connection string pymavlink cannot open (a serial device that does not exist; a UDP port that
  another socket holds) -> exit 4 (DEVICE_ERROR), ``copa uav: cannot open ...``;
- a vehicle that never sends a heartbeat -> the flight aborts after ``flight.heartbeat_timeout_s``
  (2 s here) with ``no heartbeat from the autopilot within 2 s``, exit 5 (FAILSAFE);
- a calibration that is missing, does not parse, or whose image size differs from the vehicle's
  camera -> exit 2 (CONFIG_ERROR), one line naming the file or the sizes.

The robot's files (deploy/): ``uav-robot.yaml`` loads and, run here, stops at its first missing
robot file in one line; ``systemd/copa-uav.service`` passes ``systemd-analyze verify`` (but for the
robot's executable) and restarts only on the start-up failures 3 and 4; the camera calibration
script of deploy/README.md recovers the simulated camera's calibration from synthetic chessboard
pictures taken through it.

PX4's rules, with the three processes on loopback (``experiments.loopback.LoopbackFlight``, the UGV
parked: ``configs/scenarios/parked.yaml``). Between the vehicle and the agent sits ``SetpointRelay``
(this file): a UDP relay that forwards every MAVLink frame both ways, except the agent's
SET_ATTITUDE_TARGET while told to drop them, and counts and stamps the setpoints it sees. A
person's ground station is the project's own ``MavlinkLink`` talking straight to the vehicle's
listen port (the vehicle answers whoever talks to it, as PX4 does).

- the prestream cut: the agent arms, takes off and streams, but none of its setpoints reach the
  vehicle; the vehicle refuses every OFFBOARD request, the agent gives up after its attempts, lands
  the vehicle and exits 5 by itself;
- a stalled stream: while following, the setpoints stop for ``STALL_S`` (> COM_OF_LOSS_T = 1 s);
  the vehicle leaves OFFBOARD (hold, then its COM_OBL_RC_ACT = 4 land); the agent notices the mode
  change, stops streaming, never asks for OFFBOARD again, and exits 0 once the vehicle has landed;
- ``--no-arm``: the agent never arms and never streams before it has a relative state; the vehicle
  refuses the person's OFFBOARD while nothing streams; once the person has armed and taken off,
  the agent finds the bundle and streams; the person's OFFBOARD is accepted and the agent follows;
  when the person takes the vehicle back (AUTO.LOITER) the agent waits for the pilot again; it
  exits 0 on SIGTERM.
"""

from __future__ import annotations

import os
import select
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from common.config import REPO_ROOT
from common.security import Identity
from experiments.loopback import LoopbackFlight, free_udp_port
from sim.loopback import copa_command, endpoint, free_tcp_port, make_test_pki, wait_until
from uav_agent.mavlink import MavlinkLinkConfig, make_link, px4
from uav_agent.mavlink.config import GimbalV2Config

pytestmark = pytest.mark.integration

RUN_TIMEOUT_S = 40.0  # one `copa uav` run that must fail (interpreter start on a loaded machine included)
FLIGHT_START_S = 90.0  # interpreters' start, heartbeat, preflight, arming, takeoff, first tag
PHASE_TIMEOUT_S = 30.0
STALL_S = 2.5  # > COM_OF_LOSS_T (1 s, configs/mavlink.yaml) + the vehicle's loop latency
SCENARIO = "scenarios/parked.yaml"
SET_ATTITUDE_TARGET = 82  # MAVLink message id
STREAM_WINDOW_S = 1.5
STREAM_MIN_HZ = 10.0  # 5x PX4's minimum offboard setpoint rate (2 Hz)
STREAM_MAX_GAP_S = 0.5  # half of COM_OF_LOSS_T (1 s, configs/mavlink.yaml)


# ---------------------------------------------------------------------------------------------- bad input


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("uav-cli-pki")
    return str(make_test_pki(d / "pki", "uavcli", extra=[Identity("uav", "uav1")]))


def copa_uav(pki: str, *args: str, config: str = "uav.yaml", mavlink: str | None = None) -> subprocess.CompletedProcess:
    """``copa uav`` with a TLS session on a free loopback port (connecting to nobody)."""
    cmd = copa_command() + ["uav", "--config", config, "--fleet", "uavcli", "--pki", pki, "--listen",
                            endpoint(free_tcp_port()), "--connect", endpoint(free_tcp_port()),
                            "--mavlink", mavlink or f"udpin:127.0.0.1:{free_udp_port()}", *args]
    return subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
                          env=dict(os.environ, RERUN_ANALYTICS="0"))


def error_lines(r: subprocess.CompletedProcess) -> list[str]:
    """The one-line errors ``run_node`` prints (``copa uav: ...``)."""
    return [ln for ln in r.stderr.splitlines() if ln.startswith("copa uav: ")]


def assert_one_line_error(r: subprocess.CompletedProcess, code: int, *words: str) -> str:
    assert r.returncode == code, (r.returncode, r.stderr[-3000:])
    assert "Traceback" not in r.stderr and "Traceback" not in r.stdout, r.stderr[-3000:]
    lines = error_lines(r)
    assert len(lines) == 1, r.stderr[-3000:]
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def test_a_connection_pymavlink_cannot_open(pki):
    r = copa_uav(pki, "--duration", "5", mavlink="serial:/dev/copa-no-such-tty:57600")
    assert_one_line_error(r, 4, "cannot open serial:/dev/copa-no-such-tty:57600", "No such file")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:  # the port another program listens on
        held.bind(("127.0.0.1", 0))
        port = held.getsockname()[1]
        r = copa_uav(pki, "--duration", "5", mavlink=f"udpin:127.0.0.1:{port}")
    assert_one_line_error(r, 4, f"cannot open udpin:127.0.0.1:{port}", "Address already in use")


def test_a_vehicle_that_never_sends_a_heartbeat(pki, tmp_path):
    cfg = tmp_path / "uav.yaml"
    text = (Path(REPO_ROOT) / "configs" / "uav.yaml").read_text()
    assert "heartbeat_timeout_s: 30.0" in text
    cfg.write_text(text.replace("heartbeat_timeout_s: 30.0", "heartbeat_timeout_s: 2.0"))
    t0 = time.monotonic()
    r = copa_uav(pki, "--duration", "30", config=str(cfg))  # nothing ever sends to its UDP port
    wall = time.monotonic() - t0
    assert r.returncode == 5, (r.returncode, r.stderr[-3000:])  # FAILSAFE: the flight aborted
    assert "Traceback" not in r.stderr
    aborted = [ln for ln in r.stderr.splitlines() if "ERROR" in ln and "flight aborted" in ln]
    assert len(aborted) == 1 and aborted[0].endswith("no heartbeat from the autopilot within 2 s"), r.stderr[-3000:]
    assert wall < RUN_TIMEOUT_S - 10.0  # it gave up at its timeout, not at --duration


def _perception_with(tmp_path: Path, calibration: str) -> Path:
    """An agent config whose perception config points at ``calibration``."""
    conf = Path(REPO_ROOT) / "configs"
    perc = tmp_path / "perception.yaml"
    text = (conf / "perception.yaml").read_text()
    assert "calibration: calibration/sim_camera.yaml" in text
    perc.write_text(text.replace("calibration: calibration/sim_camera.yaml", f"calibration: {calibration}")
                    .replace("bundle: bundle.yaml", f"bundle: {conf / 'bundle.yaml'}"))
    agent = tmp_path / "uav.yaml"
    text = (conf / "uav.yaml").read_text()
    assert "perception_config: perception.yaml" in text
    agent.write_text(text.replace("perception_config: perception.yaml", f"perception_config: {perc}"))
    return agent


def test_a_missing_unparsable_or_mismatched_calibration(pki, tmp_path):
    missing = tmp_path / "no_such_camera.yaml"
    r = copa_uav(pki, "--duration", "5", config=str(_perception_with(tmp_path, str(missing))))
    assert_one_line_error(r, 2, "calibration", "not found", str(missing))

    garbage = tmp_path / "garbage.yaml"
    garbage.write_text("camera_matrix: [not, closed\n")
    r = copa_uav(pki, "--duration", "5", config=str(_perception_with(tmp_path, str(garbage))))
    assert_one_line_error(r, 2, str(garbage), "does not parse")

    hd = tmp_path / "hd_camera.yaml"  # a valid calibration of a 1280 x 720 camera; the vehicle's is 640 x 480
    text = (Path(REPO_ROOT) / "configs" / "calibration" / "sim_camera.yaml").read_text()
    hd.write_text(text.replace("image_width: 640", "image_width: 1280").replace("image_height: 480",
                                                                                "image_height: 720"))
    r = copa_uav(pki, "--duration", "5", config=str(_perception_with(tmp_path, str(hd))))
    assert_one_line_error(r, 2, "(1280, 720)", "(640, 480)")


# ---------------------------------------------------------------------------------------------- deploy/


DEPLOY = Path(REPO_ROOT) / "deploy"


def test_the_robot_config_loads_and_stops_at_the_first_missing_robot_file():
    from uav_agent.config import load_agent_config

    cfg = load_agent_config(DEPLOY / "uav-robot.yaml")
    assert cfg.flight.arm is False and cfg.flight.land_on_exit  # a service started at boot never arms by itself
    assert cfg.link.spec.scheme == "serial" and cfg.link.signing is not None
    assert str(cfg.link.signing.timestamp_file).startswith("/var/lib/copa/")  # the unit's StateDirectory
    cam = cfg.vehicle().camera
    assert (cfg.camera.width_px, cfg.camera.height_px) == (cam.width_px, cam.height_px)  # the calibrated size
    r = subprocess.run(copa_command() + ["uav", "--config", str(DEPLOY / "uav-robot.yaml"), "--duration", "1"],
                       cwd=REPO_ROOT, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert_one_line_error(r, 2, "/etc/copa/")


def _unit(path: Path) -> dict[str, str]:
    out = {}
    for line in path.read_text().splitlines():
        if "=" in line and not line.lstrip().startswith(("#", "[")):
            k, v = line.split("=", 1)
            out[k.strip()] = v.strip()
    return out


def test_the_uav_unit_runs_the_robot_config_and_restarts_only_before_a_flight(tmp_path):
    import shutil

    unit = DEPLOY / "systemd" / "copa-uav.service"
    u = _unit(unit)
    assert u["ExecStart"] == "/opt/copa/.venv/bin/copa uav --config /etc/copa/uav.yaml"
    assert u["Restart"] == "on-failure" and u["KillSignal"] == "SIGTERM"
    prevented = set(u["RestartPreventExitStatus"].split())
    assert {"1", "2", "5", "SIGKILL"} <= prevented and not {"3", "4"} & prevented
    assert "/etc/copa" in u["ReadOnlyPaths"] and u["StateDirectory"] == "copa"
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze not installed")
    copy = tmp_path / unit.name
    copy.write_text(unit.read_text())
    r = subprocess.run(["systemd-analyze", "verify", str(copy)], capture_output=True, text=True, timeout=60)
    problems = [ln for ln in (r.stdout + r.stderr).splitlines()
                if ln.strip() and "/opt/copa/.venv/bin/copa is not executable" not in ln]
    assert not problems, problems


def _readme_calibration_script() -> str:
    text = (DEPLOY / "README.md").read_text()
    block = text.split("<!-- calibrate.py: begin -->", 1)[1].split("<!-- calibrate.py: end -->", 1)[0]
    code = block.split("```python", 1)[1].split("```", 1)[0]
    return "\n".join(line[3:] if line.startswith("   ") else line for line in code.splitlines())


def _chessboard_pictures(folder: Path, calib, n: int = 14, cols: int = 9, rows: int = 6, square_m: float = 0.025):
    """Pictures of a chessboard (cols x rows inner corners) through ``calib`` (its lens distortion),
    at 0.25-0.6 m and tilted, with a little noise: what step 2 of the procedure takes."""
    import cv2
    import numpy as np

    S = 60  # texture px per square
    tex = np.full(((rows + 3) * S, (cols + 3) * S), 255, np.float32)
    for i in range(cols + 1):
        for j in range(rows + 1):
            if (i + j) % 2 == 0:
                tex[(j + 1) * S:(j + 2) * S, (i + 1) * S:(i + 2) * S] = 0
    w, h = calib.size
    ss = 2  # supersampled, then box-filtered: edges integrated over each pixel as a sensor does
    u, v = np.meshgrid((np.arange(w * ss) - (ss - 1) / 2) / ss, (np.arange(h * ss) - (ss - 1) / 2) / ss)
    xy = calib.undistort_normalized(np.stack([u.ravel(), v.ravel()], 1))
    rays = np.column_stack([xy, np.ones(len(xy))])
    rng = np.random.default_rng(0)
    centre_B = np.array([(cols - 1) / 2 * square_m, (rows - 1) / 2 * square_m, 0.0])
    aims = [(u_, v_) for u_ in (0.2, 0.5, 0.8) for v_ in (0.2, 0.5, 0.8)]  # the whole image, corners included
    for k in range(n):
        R = cv2.Rodrigues(rng.normal(0.0, 0.3, 3))[0]
        a_u, a_v = aims[k % len(aims)]
        ray = np.append(calib.undistort_normalized(np.array([[a_u * w, a_v * h]]))[0], 1.0)
        t = ray * rng.uniform(0.3, 0.45) - R @ centre_B  # the board's centre on that ray
        m = rays @ np.linalg.inv(np.column_stack([R[:, 0], R[:, 1], t])).T  # board-plane point of each pixel
        X, Y = m[:, 0] / m[:, 2], m[:, 1] / m[:, 2]
        mx = ((X / square_m + 2.0) * S - 0.5).reshape(h * ss, w * ss).astype(np.float32)
        my = ((Y / square_m + 2.0) * S - 0.5).reshape(h * ss, w * ss).astype(np.float32)
        fine = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderValue=128.0)
        img = cv2.resize(fine, (w, h), interpolation=cv2.INTER_AREA) + rng.normal(0.0, 2.0, (h, w))
        cv2.imwrite(str(folder / f"view_{k:02d}.png"), np.clip(img, 0, 255).astype(np.uint8))


def test_the_readme_calibration_procedure_recovers_the_simulated_camera(tmp_path):
    import numpy as np

    from common.camera import DEFAULT_CALIBRATION, load_calibration

    truth = load_calibration(DEFAULT_CALIBRATION)
    pics = tmp_path / "calib"
    pics.mkdir()
    _chessboard_pictures(pics, truth)
    script = tmp_path / "calibrate.py"
    script.write_text(_readme_calibration_script())
    out = tmp_path / "camera.yaml"
    r = subprocess.run([sys.executable, str(script), str(pics / "*.png"), str(out), "9", "6", "0.025"], cwd=REPO_ROOT,
                       capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
                       env=dict(os.environ, PYTHONPATH=str(REPO_ROOT)))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "RMS reprojection error" in r.stdout
    got = load_calibration(out)  # the agent's reader
    assert got.size == truth.size
    assert np.allclose([got.fx_px, got.fy_px], [truth.fx_px, truth.fy_px], rtol=0.01), (got.K, truth.K)
    assert np.allclose([got.cx_px, got.cy_px], [truth.cx_px, truth.cy_px], atol=2.0), (got.K, truth.K)
    # the lens model agrees over the field the pictures covered (the agent's own undistortion)
    pts = np.array([[80.0, 60.0], [560.0, 420.0], [560.0, 60.0], [80.0, 420.0], [320.0, 240.0]])
    err_px = np.abs(got.undistort_normalized(pts) - truth.undistort_normalized(pts)).max() * truth.fx_px
    assert err_px < 1.0, err_px


# ---------------------------------------------------------------------------------------------- PX4 rules


def _frames(data: bytes):
    """(message id, frame bytes) of each MAVLink frame in a datagram (v2: 0xFD, v1: 0xFE)."""
    i = 0
    while i < len(data):
        magic = data[i]
        if magic == 0xFD and i + 10 <= len(data):
            n, incompat = data[i + 1], data[i + 2]
            size = 10 + n + 2 + (13 if incompat & 0x01 else 0)
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        elif magic == 0xFE and i + 6 <= len(data):
            size, msgid = 6 + data[i + 1] + 2, data[i + 5]
        else:  # not a frame start: pass the rest on unchanged
            yield -1, data[i:]
            return
        yield msgid, data[i:i + size]
        i += size


class SetpointRelay:
    """UDP relay vehicle <-> agent on 127.0.0.1 (module docstring). The vehicle sends to
    ``vehicle_side_port`` (its --mavlink-out); the agent's udpin port gets the vehicle's frames from
    the relay's other socket and answers there; the agent's frames go on to ``vehicle_port`` (the
    vehicle's --mavlink-listen). ``drop`` (an Event): drop the agent's SET_ATTITUDE_TARGET."""

    def __init__(self, agent_port: int, vehicle_port: int):
        self.agent_addr, self.vehicle_addr = ("127.0.0.1", agent_port), ("127.0.0.1", vehicle_port)
        self.v_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.v_sock.bind(("127.0.0.1", 0))
        self.a_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.a_sock.bind(("127.0.0.1", 0))
        self.vehicle_side_port = self.v_sock.getsockname()[1]
        self.drop = threading.Event()
        self.lock = threading.Lock()
        self.passed: list[float] = []  # monotonic arrival times of the setpoints passed on
        self.dropped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="relay", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.v_sock, self.a_sock], [], [], 0.05)
            for s in ready:
                try:
                    data, _ = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self.v_sock:
                    self._send(self.a_sock, data, self.agent_addr)
                    continue
                now, out = time.monotonic(), b""
                for msgid, frame in _frames(data):
                    if msgid == SET_ATTITUDE_TARGET:
                        with self.lock:
                            if self.drop.is_set():
                                self.dropped += 1
                                continue
                            self.passed.append(now)
                    out += frame
                if out:
                    self._send(self.v_sock, out, self.vehicle_addr)

    @staticmethod
    def _send(sock, data, addr) -> None:
        try:
            sock.sendto(data, addr)
        except OSError:
            pass  # nobody listening yet (ICMP port unreachable)

    def passed_since(self, t0: float) -> int:
        with self.lock:
            return sum(1 for t in self.passed if t >= t0)

    def largest_gap_since(self, t0: float, t1: float) -> float:
        """The longest time (s) in [t0, t1] with no setpoint passed, the window's ends included."""
        with self.lock:
            ts = [t0] + [t for t in self.passed if t0 <= t <= t1] + [t1]
        return max(b - a for a, b in zip(ts, ts[1:]))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.v_sock.close()
        self.a_sock.close()


class RelayedFlight:
    """A ``LoopbackFlight`` on SCENARIO with a ``SetpointRelay`` between the vehicle and the agent,
    the vehicle listening on a known port (for a person's ground station)."""

    def __init__(self, log_dir: Path, uav_args: list[str] | None = None):
        self.flight = LoopbackFlight(SCENARIO, "uav.yaml", "ugv.yaml", log_dir=log_dir, extra_uav_args=uav_args)
        self.vehicle_port = free_udp_port()
        self.relay = SetpointRelay(self.flight.mavlink_port, self.vehicle_port)
        # the last of a repeated option wins: the vehicle sends to the relay and listens on vehicle_port
        self.flight.extra["vehicle"] += ["--mavlink-out", f"127.0.0.1:{self.relay.vehicle_side_port}",
                                         "--mavlink-listen", f"127.0.0.1:{self.vehicle_port}"]

    def __enter__(self) -> "RelayedFlight":
        try:
            self.flight.start()
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.flight.stop()
        finally:
            self.relay.close()

    # what the observer saw
    def vehicle_modes(self) -> list[str]:
        """The vehicle's modes while armed, in order, repeats collapsed (from SimUAVTruth; once
        disarmed PX4 reports the mode it would arm in, which says nothing about the flight)."""
        out: list[str] = []
        for m in self.flight.obs.snapshot()[0]:
            if m.armed and (not out or out[-1] != m.mode):
                out.append(m.mode)
        return out

    def agent_phases(self) -> list[str]:
        out: list[str] = []
        for e in self.flight.obs.snapshot()[1]:
            if not out or out[-1] != e.phase:
                out.append(e.phase)
        return out

    def truth(self):
        t = self.flight.obs.snapshot()[0]
        return t[-1] if t else None

    def wait_exit(self, name: str, timeout_s: float) -> int | None:
        p = self.flight.procs[name]
        try:
            return p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def why(self) -> str:
        return (f"\nvehicle modes {self.vehicle_modes()}\nagent phases {self.agent_phases()}\nrelay: "
                f"{len(self.relay.passed)} setpoints passed, {self.relay.dropped} dropped\nuav log tail:\n"
                + "\n".join(self.flight.log("uav").splitlines()[-25:]) + "\nvehicle log tail:\n"
                + "\n".join(self.flight.log("vehicle").splitlines()[-15:]))


def ground_station(port: int):
    """A person's ground station: the link to the vehicle's listen port as system 255 / MAVLink's
    mission planner component (no gimbal control, no stream requests)."""
    return make_link(MavlinkLinkConfig(connection=f"udpout:127.0.0.1:{port}", source_system=255,
                                       source_component=190, message_rates_hz={},
                                       gimbal=GimbalV2Config(take_control=False)))


@pytest.mark.slow
@pytest.mark.timeout(240)
@pytest.mark.flight
def test_a_cut_prestream_makes_the_vehicle_refuse_offboard_and_the_agent_lands(tmp_path):
    with RelayedFlight(tmp_path / "logs") as f:
        f.relay.drop.set()  # none of the agent's setpoints ever reaches the vehicle
        fl = f.flight
        assert fl.wait_phase("prestream", FLIGHT_START_S), f.why()
        rc = f.wait_exit("uav", 60.0)  # refused -> attempts used up -> land -> landed -> abort
        assert rc == 5, f"exit code {rc}" + f.why()  # FAILSAFE: the flight was aborted
        log = fl.log("uav")
        assert log.count("OFFBOARD refused (TEMPORARILY_REJECTED)") == 3, f.why()  # each of its 3 attempts
        assert "flight aborted: OFFBOARD refused 3 times" in log, f.why()
        assert "Traceback" not in log
        assert f.relay.dropped >= 50 and not f.relay.passed, f.why()  # it streamed; nothing got through
        modes = f.vehicle_modes()
        assert "OFFBOARD" not in modes and modes[-1] == "AUTO.LAND", f.why()  # landed by the agent's command
        phases = f.agent_phases()
        assert "landing" in phases[phases.index("offboard"):], f.why()
        assert wait_until(lambda: not f.truth().armed and f.truth().p_B_in_W[2] < 0.1, 5.0), f.why()


@pytest.mark.slow
@pytest.mark.timeout(240)
@pytest.mark.flight
def test_a_stalled_stream_makes_the_vehicle_leave_offboard_and_the_agent_stops_and_lets_it_land(tmp_path):
    with RelayedFlight(tmp_path / "logs") as f:
        fl = f.flight
        assert fl.wait_phase("follow", FLIGHT_START_S), f.why()
        time.sleep(2.0)
        assert f.truth().mode == "OFFBOARD" and fl.phase() == "follow", f.why()
        f.relay.drop.set()  # the stream stalls (as behind a frozen process or a dead serial line)
        time.sleep(STALL_S)
        f.relay.drop.clear()
        assert wait_until(lambda: fl.phase() == "landing", 5.0), f.why()  # the agent noticed
        t_noticed = time.monotonic()
        assert "OFFBOARD" in f.vehicle_modes() and f.vehicle_modes()[-1] != "OFFBOARD", f.why()
        rc = f.wait_exit("uav", 40.0)  # it waits for the vehicle's own failsafe landing, then ends
        assert rc == 0, f"exit code {rc}" + f.why()
        log = fl.log("uav")
        assert "the autopilot left OFFBOARD (AUTO.LOITER)" in log and "Traceback" not in log, f.why()
        # it stopped streaming once it noticed (the 0.3 s allow for a cycle in flight) and never asked
        # for OFFBOARD again: the vehicle held, then landed by its COM_OBL_RC_ACT = 4
        assert f.relay.passed_since(t_noticed + 0.3) == 0, f.why()
        modes = f.vehicle_modes()
        i = modes.index("OFFBOARD")
        assert modes[i + 1:] == ["AUTO.LOITER", "AUTO.LAND"], f.why()
        assert not f.truth().armed and f.truth().p_B_in_W[2] < 0.1, f.why()
        phases = f.agent_phases()
        assert phases[phases.index("follow"):][:2] == ["follow", "landing"], f.why()
        assert log.rstrip().count("flight: landed") == 1, f.why()  # it waited for the touchdown, then ended


@pytest.mark.slow
@pytest.mark.timeout(240)
@pytest.mark.flight
def test_no_arm_flies_only_once_a_person_armed_and_switched_to_offboard(tmp_path):
    with RelayedFlight(tmp_path / "logs", uav_args=["--no-arm"]) as f:
        fl = f.flight
        assert fl.wait_phase("wait_tag", FLIGHT_START_S), f.why()  # heartbeat, preflight done
        with ground_station(f.vehicle_port) as gcs:
            assert gcs.wait_heartbeat(10.0) is not None
            time.sleep(2.0)  # the agent, on the ground, with nothing seen: it neither arms nor streams
            assert not f.truth().armed and not f.relay.passed, f.why()
            assert gcs.arm().accepted, f.why()
            assert gcs.wait_armed(True, 3.0), f.why()
            r = gcs.set_mode(px4.OFFBOARD)  # nothing streams: PX4 refuses
            assert not r.accepted and r.name == "TEMPORARILY_REJECTED", (r, f.why())
            assert gcs.takeoff(2.0).accepted, f.why()
            assert wait_until(lambda: fl.phase() == "wait_pilot", PHASE_TIMEOUT_S), f.why()  # bundle seen
            assert wait_until(lambda: f.relay.passed, 5.0), f.why()  # its first relative state: it streams
            t0 = time.monotonic()
            time.sleep(STREAM_WINDOW_S)
            # a stream PX4 takes (> 2 Hz, no gap near COM_OF_LOSS_T); its rate is the benchmark's
            # (`copa demo`'s largest gap): on a loaded 2-core machine the first cycles after the
            # first tag pose, estimator replay and cold QPs beside the simulator, ran at ~25 Hz
            assert f.relay.passed_since(t0) >= STREAM_MIN_HZ * STREAM_WINDOW_S, f.why()
            assert f.relay.largest_gap_since(t0, time.monotonic()) < STREAM_MAX_GAP_S, f.why()
            assert f.truth().mode == "AUTO.LOITER", f.why()  # still the pilot's mode
            assert gcs.set_mode(px4.OFFBOARD).accepted, f.why()
            assert wait_until(lambda: fl.phase() == "follow", 5.0), f.why()
            time.sleep(3.0)
            assert f.truth().mode == "OFFBOARD" and fl.phase() == "follow", f.why()
            assert gcs.set_mode(px4.AUTO_LOITER).accepted, f.why()  # the person takes it back
            assert wait_until(lambda: fl.phase() == "wait_pilot", 5.0), f.why()
            assert gcs.land().accepted, f.why()
        assert "armed in POSCTL" in fl.log("vehicle") and fl.log("vehicle").count("armed in") == 1, f.why()
        fl.signal("uav", signal.SIGTERM)
        rc = f.wait_exit("uav", 10.0)
        assert rc == 0, f"exit code {rc}" + f.why()
        assert "Traceback" not in fl.log("uav")


def test_the_relay_parses_and_filters_frames():
    """The test's own relay: frames split by their lengths, setpoints recognised (v1 and v2)."""
    from uav_agent.mavlink._pymavlink import mavlink

    class Sink:
        def __init__(self):
            self.buf = b""

        def write(self, b):
            self.buf += b

    sink = Sink()
    m = mavlink.MAVLink(sink, srcSystem=1, srcComponent=191)
    m.heartbeat_send(18, 8, 0, 0, 4)
    m.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0.1, 0.2, 0.3, 0.5)
    got = [(i, len(b)) for i, b in _frames(sink.buf)]
    assert [i for i, _ in got] == [0, SET_ATTITUDE_TARGET] and sum(n for _, n in got) == len(sink.buf)
    assert struct.unpack("<B", sink.buf[:1])[0] == 0xFD
