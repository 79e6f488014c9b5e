"""The UAV agent's link to a PX4 autopilot over MAVLink 2 (pymavlink), as a driver.

``FlightControllerLink`` is the contract the UAV node uses; ``MavlinkLink`` implements it;
``make_link(MavlinkLinkConfig)`` opens one (the driver pattern of ``ugv_agent/encoders.py``).

Receive: one background thread waits on the connection's file descriptor (``poll_interval_s``,
which bounds how fast ``close()`` returns), drains every frame that arrived and keeps the latest of
each message the agent uses, converted to the project's frames by ``uav_agent.mavlink.frames``
(W z-up ENU, B FLU) and stamped on the local clock at receipt (``stamp_s``, the link's ``clock``,
default ``time.time``); the autopilot's ``time_boot_ms`` / ``time_usec`` are kept beside it.
Frames from a system other than the autopilot's (``target_system``, or the first autopilot
heartbeat heard) are dropped and counted (``unknown_sysid``); so are bad CRCs, unsigned / badly
signed / replayed frames (with signing on) and implausible values (non-finite, non-unit
quaternions). ``counters()`` returns all counts as a dict.

The same thread sends our HEARTBEAT every ``heartbeat_period_s`` as an onboard controller
(MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID; system status from
``set_system_status``), the MAV_CMD_SET_MESSAGE_INTERVAL requests of the config once per
(re)connection, and renews the signing timestamp (``uav_agent.mavlink.signing``).

Health: the link is alive while the last autopilot heartbeat is younger than ``link_timeout_s``
(3 s by default); ``health()`` gives its age and rate.

Send: ``send_rates_thrust(thrust_m_s2, omega_B)`` is SET_ATTITUDE_TARGET with body rates (FLU ->
FRD) and PX4's normalized thrust ``MPC_THR_HOVER * T / g`` (clipped to [0, 1]; the hover thrust is
read from the vehicle by ``read_vehicle_params``), attitude ignored: PX4's offboard rate control.
``command(...)`` sends a COMMAND_LONG and waits for its COMMAND_ACK with a deadline and retries
(``confirmation`` counts the re-sends; IN_PROGRESS extends the wait); the helpers arm / disarm /
set_mode / takeoff / land use it. ``read_param`` / ``set_param`` speak the parameter protocol
with retries. Every wait is bounded; nothing here raises for the vehicle's answers (a refusal is
a ``CommandResult``), only ``LinkError`` for the link itself (cannot open, no heartbeat, ...).
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from abc import ABC, abstractmethod
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from uav_agent.mavlink import frames, px4
from uav_agent.mavlink._pymavlink import mavlink, mavutil
from uav_agent.mavlink.config import ConnectionSpec, MavlinkLinkConfig
from uav_agent.mavlink.errors import LinkError
from uav_agent.mavlink.signing import SigningGuard, TimestampStore, default_timestamp_path, load_key

log = logging.getLogger(__name__)

LOG_INTERVAL_S = 5.0
SIGNING_TICK_S = 1.0
RATE_WINDOW = 20  # messages kept per type for the rate estimate
UINT32 = 1 << 32
QUAT_NORM_TOL = 0.05
REOPEN_INTERVAL_S = 1.0

MAV_STATE = {"UNINIT": 0, "BOOT": 1, "CALIBRATING": 2, "STANDBY": 3, "ACTIVE": 4, "CRITICAL": 5,
             "EMERGENCY": 6, "POWEROFF": 7, "FLIGHT_TERMINATION": 8}
LANDED_STATE_NAMES = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}


# ------------------------------------------------------------------------------------------ data


@dataclass(frozen=True)
class Heartbeat:
    """The autopilot's HEARTBEAT. stamp_s: local receipt time (s); mode decoded from custom_mode."""

    stamp_s: float
    system_id: int
    component_id: int
    autopilot: int
    vehicle_type: int
    base_mode: int
    custom_mode: int
    system_status: int
    mode: px4.Px4Mode
    armed: bool


@dataclass(frozen=True)
class Attitude:
    """q_W_B (4,) wxyz (W ENU z-up, B FLU), omega_B (3,) body rates rad/s in FLU; source message."""

    stamp_s: float
    time_boot_ms: int
    q_W_B: np.ndarray
    omega_B: np.ndarray
    source: str


@dataclass(frozen=True)
class ImuSample:
    """HIGHRES_IMU: specific force accel_B (3,) m/s^2 and rates gyro_B (3,) rad/s, both in FLU."""

    stamp_s: float
    time_usec: int
    accel_B_m_s2: np.ndarray
    gyro_B_rad_s: np.ndarray


@dataclass(frozen=True)
class LocalPosition:
    """LOCAL_POSITION_NED in W: p_B_in_W (3,) m, v_B_in_W (3,) m/s (origin: PX4's local origin)."""

    stamp_s: float
    time_boot_ms: int
    p_B_in_W: np.ndarray
    v_B_in_W: np.ndarray


@dataclass(frozen=True)
class LandedState:
    stamp_s: float
    landed_state: int  # MAV_LANDED_STATE

    @property
    def name(self) -> str:
        return LANDED_STATE_NAMES.get(self.landed_state, str(self.landed_state))


@dataclass(frozen=True)
class Battery:
    """SYS_STATUS battery: voltage_v (V), current_a (A), remaining_frac in [0, 1]; None if not sent."""

    stamp_s: float
    voltage_v: float | None
    current_a: float | None
    remaining_frac: float | None


@dataclass(frozen=True)
class GimbalFeedback:
    """gimbal_angle theta (rad; 0 = optical axis along -z_B) and gimbal_rate (rad/s); source
    'device' (GIMBAL_DEVICE_ATTITUDE_STATUS) or 'commanded' (a servo without sensor)."""

    stamp_s: float
    time_boot_ms: int
    gimbal_angle: float
    gimbal_rate: float
    source: str


@dataclass(frozen=True)
class CommandAck:
    stamp_s: float
    command: int
    result: int
    progress: int


@dataclass(frozen=True)
class ParamValue:
    stamp_s: float
    name: str
    value: float | int
    param_type: int
    index: int
    count: int


@dataclass(frozen=True)
class AutopilotVersion:
    stamp_s: float
    capabilities: int
    flight_sw_version: int
    vendor_id: int
    product_id: int
    uid: int

    @property
    def flight_sw_version_str(self) -> str:
        v = self.flight_sw_version
        return f"{v >> 24 & 0xFF}.{v >> 16 & 0xFF}.{v >> 8 & 0xFF}"


@dataclass(frozen=True)
class CommandResult:
    """The outcome of ``command()``: result is a MAV_RESULT, or None when no ack came in time."""

    command: int
    result: int | None
    attempts: int
    elapsed_s: float

    @property
    def accepted(self) -> bool:
        return self.result == px4.MavResult.ACCEPTED

    @property
    def name(self) -> str:
        return px4.result_name(self.result)

    def __bool__(self) -> bool:
        return self.accepted


@dataclass(frozen=True)
class LinkHealth:
    """alive: heartbeat younger than link_timeout_s; heartbeat_age_s (inf before the first);
    heartbeat_rate_hz; rates_hz: receive rate of each message type kept."""

    alive: bool
    heartbeat_age_s: float
    heartbeat_rate_hz: float
    rates_hz: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class VehicleParams:
    """What the agent needs from PX4: hover thrust (normalized), offboard-loss timeout (s), action."""

    hover_thrust: float
    offboard_loss_timeout_s: float
    offboard_loss_action: int


# ------------------------------------------------------------------------------------------ contract


class FlightControllerLink(ABC):
    """The UAV agent's view of the flight controller (attitude in, setpoints and commands out)."""

    name: str = "flight-controller"

    @abstractmethod
    def wait_heartbeat(self, timeout_s: float) -> Heartbeat:
        """Block until the autopilot's heartbeat (at most timeout_s); LinkError if none."""

    @abstractmethod
    def heartbeat(self) -> Heartbeat | None: ...

    @abstractmethod
    def attitude(self) -> Attitude | None: ...

    @abstractmethod
    def local_position(self) -> LocalPosition | None: ...

    @abstractmethod
    def gimbal_device(self) -> GimbalFeedback | None: ...

    @abstractmethod
    def health(self) -> LinkHealth: ...

    @abstractmethod
    def send_rates_thrust(self, thrust_m_s2: float, omega_B: np.ndarray) -> bool:
        """Body-rate setpoint: mass-normalized thrust (m/s^2) and Omega_B (3,) rad/s in FLU."""

    @abstractmethod
    def command(self, command: int, params: tuple[float, ...] = (), timeout_s: float | None = None,
                retries: int | None = None) -> CommandResult: ...

    @abstractmethod
    def counters(self) -> dict[str, int]: ...

    @abstractmethod
    def close(self) -> None: ...

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ------------------------------------------------------------------------------------------ rates


class _RateMeter:
    def __init__(self, n: int = RATE_WINDOW):
        self.stamps: collections.deque[float] = collections.deque(maxlen=n)

    def add(self, t: float) -> None:
        self.stamps.append(t)

    def rate_hz(self, now: float) -> float:
        s = self.stamps
        if len(s) < 2:
            return 0.0
        span = max(now, s[-1]) - s[0]
        return (len(s) - 1) / span if span > 0 else 0.0


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _interval_us(rate_hz: float) -> float:
    """MAV_CMD_SET_MESSAGE_INTERVAL's param2 for a rate (Hz): 1e6 / rate, or -1 (stop) for 0."""
    return -1.0 if rate_hz <= 0 else 1e6 / float(rate_hz)


def _quat_ok(q: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(q))) and abs(float(np.linalg.norm(q)) - 1.0) < QUAT_NORM_TOL


# ------------------------------------------------------------------------------------------ the link


class MavlinkLink(FlightControllerLink):
    """pymavlink link to PX4 (see module docstring). Opens on construction; ``close()`` it."""

    name = "mavlink"

    def __init__(self, cfg: MavlinkLinkConfig, clock: Callable[[], float] = time.time):
        self.cfg = cfg
        self.spec: ConnectionSpec = cfg.spec
        self._clock = clock
        self._t0 = clock()
        self._io_lock = threading.RLock()  # the pymavlink object (parse, send, signing state)
        self._cond = threading.Condition(threading.Lock())  # the state below
        self._cmd_lock = threading.Lock()  # one command / parameter transaction at a time
        self._stop = threading.Event()
        self._counts: Counter[str] = Counter({k: 0 for k in (
            "messages", "bad_crc", "bad_data", "unknown_sysid", "unknown_msgid", "implausible", "rx_errors",
            "send_errors", "setpoints_sent", "setpoints_rejected", "gimbal_without_attitude")})
        self._last_log: dict[str, float] = {}
        self._meters: dict[str, _RateMeter] = collections.defaultdict(_RateMeter)
        self.target_system = cfg.target_system
        self._heartbeat: Heartbeat | None = None
        self._hb_meter = _RateMeter()
        self._att_q: Attitude | None = None
        self._att_e: Attitude | None = None
        self._imu: ImuSample | None = None
        self._pos: LocalPosition | None = None
        self._landed: LandedState | None = None
        self._battery: Battery | None = None
        self._gimbal: GimbalFeedback | None = None
        self._acks: dict[int, tuple[int, CommandAck]] = {}
        self._ack_seq = 0
        self._params: dict[str, tuple[int, ParamValue]] = {}
        self._param_seq = 0
        self._version: AutopilotVersion | None = None
        self._hb_count = 0
        self._system_status = MAV_STATE["STANDBY"]
        self.hover_thrust: float | None = None
        self.vehicle_params: VehicleParams | None = None
        self._last_setpoint_s: float | None = None
        self._max_setpoint_gap_s = 0.0
        self._rates_requested_for = -1  # heartbeat-session counter the interval requests were sent for
        self._session = 0  # +1 each time the link goes from lost to alive
        self._guard: SigningGuard | None = None
        self.conn = self._open()
        self.gimbal = None
        self._thread = threading.Thread(target=self._run, name="mavlink-rx", daemon=True)
        self._thread.start()
        from uav_agent.mavlink.gimbal import make_gimbal

        self.gimbal = make_gimbal(cfg.gimbal, self)

    # ---------------------------------------------------------------- open / close
    def _open(self):
        spec = self.spec
        try:
            conn = mavutil.mavlink_connection(
                spec.pymavlink_device(), baud=spec.baud or self.cfg.baud, source_system=self.cfg.source_system,
                source_component=self.cfg.source_component, autoreconnect=False, robust_parsing=True)
        except Exception as err:  # noqa: BLE001 - socket.gaierror, OSError, SerialException, ValueError
            raise LinkError(f"cannot open {spec.text}: {_one_line(err)}") from None
        if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # pragma: no cover - see _pymavlink
            conn.close()
            raise LinkError("pymavlink is not in MAVLink 2 mode")
        if self.cfg.signing is not None:
            s = self.cfg.signing
            try:
                key = load_key(s.key_file)
                store = TimestampStore(s.timestamp_file or default_timestamp_path(s.key_file))
                self._guard = SigningGuard(key, store, link_id=s.link_id, reserve_s=s.reserve_s, clock=self._clock)
                self._guard.attach(conn.mav)
            except Exception:
                conn.close()
                raise
        return conn

    def close(self) -> None:
        """Stop the receive thread (within ~poll_interval_s), persist the signing timestamp, close."""
        if self._stop.is_set():
            return
        self._stop.set()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=self.cfg.poll_interval_s * 10 + 1.0)
        with self._io_lock:
            if self._guard is not None:
                self._guard.close()
            try:
                self.conn.close()
            except Exception:  # noqa: BLE001
                pass

    @property
    def closed(self) -> bool:
        return self._stop.is_set()

    # ---------------------------------------------------------------- time
    def _now(self) -> float:
        return self._clock()

    def _boot_ms(self) -> int:
        return int((self._now() - self._t0) * 1e3) % UINT32

    # ---------------------------------------------------------------- receive thread
    def _run(self) -> None:
        next_hb = self._now()
        next_tick = self._now() + SIGNING_TICK_S
        while not self._stop.is_set():
            try:
                ready = self.conn.select(self.cfg.poll_interval_s)
            except Exception:  # noqa: BLE001 - closed under us
                ready = False
                self._stop.wait(self.cfg.poll_interval_s)
            if self._stop.is_set():
                break
            if ready:
                self._drain()
            now = self._now()
            if now >= next_hb:
                self._send_heartbeat()
                next_hb = now + self.cfg.heartbeat_period_s
            if self._guard is not None and now >= next_tick:
                with self._io_lock:
                    self._guard.tick()
                next_tick = now + SIGNING_TICK_S
            self._maybe_request_rates()

    def _drain(self) -> None:
        for _ in range(10000):  # bounded: at most this many frames per wake-up
            with self._io_lock:
                try:
                    msg = self.conn.recv_msg()
                except Exception as err:  # noqa: BLE001 - socket / serial failure
                    self._count("rx_errors", f"receive failed: {_one_line(err)}")
                    if self.spec.scheme == "serial":
                        self._reopen()
                    return
            if msg is None:
                return
            try:
                self._handle(msg)
            except Exception as err:  # noqa: BLE001 - a malformed message never kills the thread
                self._count("implausible", f"cannot use {msg.get_type()}: {_one_line(err)}")

    def _reopen(self) -> None:
        self._stop.wait(REOPEN_INTERVAL_S)
        if self._stop.is_set():
            return
        with self._io_lock:
            try:
                self.conn.close()
            except Exception:  # noqa: BLE001
                pass
            try:
                mav_signing = self.conn.mav.signing
                self.conn = mavutil.mavlink_connection(
                    self.spec.pymavlink_device(), baud=self.spec.baud or self.cfg.baud,
                    source_system=self.cfg.source_system, source_component=self.cfg.source_component,
                    autoreconnect=False, robust_parsing=True)
                if self._guard is not None:
                    self.conn.mav.signing = mav_signing
                    self.conn.mav.check_signature = self._guard.check
                    self._guard.mav = self.conn.mav
            except Exception as err:  # noqa: BLE001
                self._count("rx_errors", f"cannot reopen {self.spec.text}: {_one_line(err)}")

    def _count(self, what: str, text: str | None = None) -> None:
        self._counts[what] += 1
        if text is None:
            return
        now = time.monotonic()
        if now - self._last_log.get(what, -math.inf) >= LOG_INTERVAL_S:
            self._last_log[what] = now
            log.warning("mavlink %s: %s (%s: %d in total)", self.spec.text, text, what, self._counts[what])

    def _handle(self, msg) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            if "CRC" in reason:
                self._count("bad_crc", reason)
            elif "signature" in reason:
                pass  # counted by the signing guard (unsigned / bad_signature / replay)
            else:
                self._count("bad_data", reason[:80])
            return
        if mtype.startswith("UNKNOWN_"):
            self._count("unknown_msgid")
            return
        src = msg.get_srcSystem()
        now = self._now()
        if mtype == "HEARTBEAT":
            self._on_heartbeat(msg, src, now)
            return
        if self.target_system == 0 or src != self.target_system:
            self._count("unknown_sysid")
            return
        handler = self._HANDLERS.get(mtype)
        if handler is None:
            return
        self._counts["messages"] += 1
        self._meters[mtype].add(now)
        handler(self, msg, now)

    def _on_heartbeat(self, m, src: int, now: float) -> None:
        autopilot_like = (m.autopilot != mavlink.MAV_AUTOPILOT_INVALID and m.type not in (
            mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_TYPE_GIMBAL))
        if self.target_system == 0 and autopilot_like and m.get_srcComponent() == self.cfg.target_component:
            self.target_system = src
            log.info("mavlink %s: autopilot is system %d", self.spec.text, src)
        if src != self.target_system:
            self._count("unknown_sysid")
            return
        if not autopilot_like or m.get_srcComponent() != self.cfg.target_component:
            return  # another component of the vehicle (camera, gimbal): not the link's heartbeat
        self._counts["messages"] += 1
        hb = Heartbeat(now, src, m.get_srcComponent(), m.autopilot, m.type, m.base_mode, m.custom_mode,
                       m.system_status, px4.decode_custom_mode(m.custom_mode), px4.is_armed(m.base_mode))
        with self._cond:
            was_alive = self._heartbeat is not None and now - self._heartbeat.stamp_s < self.cfg.link_timeout_s
            if not was_alive:
                self._session += 1
            if self._heartbeat is None or self._heartbeat.mode != hb.mode or self._heartbeat.armed != hb.armed:
                log.info("mavlink: vehicle %s, %s", hb.mode.name, "armed" if hb.armed else "disarmed")
            self._heartbeat = hb
            self._hb_meter.add(now)
            self._hb_count += 1
            self._cond.notify_all()

    def _on_attitude_quaternion(self, m, now: float) -> None:
        q = np.array([m.q1, m.q2, m.q3, m.q4], dtype=float)
        w = np.array([m.rollspeed, m.pitchspeed, m.yawspeed], dtype=float)
        if not (_quat_ok(q) and np.all(np.isfinite(w))):
            self._count("implausible", "ATTITUDE_QUATERNION with a non-unit or non-finite value")
            return
        a = Attitude(now, m.time_boot_ms, frames.q_ned_frd_to_w_b(q), frames.frd_to_flu(w), "ATTITUDE_QUATERNION")
        with self._cond:
            self._att_q = a

    def _on_attitude(self, m, now: float) -> None:
        if not _finite(m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed):
            self._count("implausible", "ATTITUDE with a non-finite value")
            return
        q = frames.quat_from_euler_zyx(m.roll, m.pitch, m.yaw)
        w = np.array([m.rollspeed, m.pitchspeed, m.yawspeed], dtype=float)
        a = Attitude(now, m.time_boot_ms, frames.q_ned_frd_to_w_b(q), frames.frd_to_flu(w), "ATTITUDE")
        with self._cond:
            self._att_e = a

    def _on_highres_imu(self, m, now: float) -> None:
        acc = np.array([m.xacc, m.yacc, m.zacc], dtype=float)
        gyro = np.array([m.xgyro, m.ygyro, m.zgyro], dtype=float)
        if not (np.all(np.isfinite(acc)) and np.all(np.isfinite(gyro))):
            self._count("implausible", "HIGHRES_IMU with a non-finite value")
            return
        with self._cond:
            self._imu = ImuSample(now, m.time_usec, frames.frd_to_flu(acc), frames.frd_to_flu(gyro))

    def _on_local_position(self, m, now: float) -> None:
        p = np.array([m.x, m.y, m.z], dtype=float)
        v = np.array([m.vx, m.vy, m.vz], dtype=float)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            self._count("implausible", "LOCAL_POSITION_NED with a non-finite value")
            return
        with self._cond:
            self._pos = LocalPosition(now, m.time_boot_ms, frames.ned_to_w(p), frames.ned_to_w(v))

    def _on_extended_sys_state(self, m, now: float) -> None:
        with self._cond:
            self._landed = LandedState(now, int(m.landed_state))

    def _on_sys_status(self, m, now: float) -> None:
        v = None if m.voltage_battery == 0xFFFF else m.voltage_battery * 1e-3
        c = None if m.current_battery < 0 else m.current_battery * 1e-2
        r = None if m.battery_remaining < 0 else m.battery_remaining * 1e-2
        with self._cond:
            self._battery = Battery(now, v, c, r)

    def _on_gimbal_status(self, m, now: float) -> None:
        q = np.array(m.q, dtype=float)
        if not _quat_ok(q):
            self._count("implausible", "GIMBAL_DEVICE_ATTITUDE_STATUS with a non-unit quaternion")
            return
        if m.flags & mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME or (
                m.flags & mavlink.GIMBAL_DEVICE_FLAGS_YAW_LOCK and not m.flags & mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME):
            # earth frame: remove the vehicle's yaw (delta_yaw) first (MAVLink: q_earth = q_delta_yaw * q_vehicle)
            dy = float(m.delta_yaw)
            if not math.isfinite(dy):
                self._count("implausible", "gimbal attitude in the earth frame without delta_yaw")
                return
            q = frames.gimbal_q_earth_to_vehicle(q, dy)
        att = self.attitude()
        if att is None:
            self._count("gimbal_without_attitude")
            return
        theta = frames.gimbal_angle_from_device_q(q, att.q_W_B)
        rate = float(m.angular_velocity_y)
        fb = GimbalFeedback(now, m.time_boot_ms, theta, rate if math.isfinite(rate) else 0.0, "device")
        with self._cond:
            self._gimbal = fb

    def _on_command_ack(self, m, now: float) -> None:
        if m.target_system not in (0, self.cfg.source_system):
            return
        with self._cond:
            self._ack_seq += 1
            self._acks[int(m.command)] = (self._ack_seq, CommandAck(now, int(m.command), int(m.result),
                                                                    int(getattr(m, "progress", 0) or 0)))
            self._cond.notify_all()

    def _on_param_value(self, m, now: float) -> None:
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode("ascii", "replace")
        name = name.rstrip("\x00")
        try:
            if self.cfg.param_encoding == "bytewise":
                value = px4.decode_param(m.param_value, m.param_type)
            else:
                value = float(m.param_value) if m.param_type == px4.PARAM_REAL32 else int(round(m.param_value))
        except ValueError as err:
            self._count("implausible", f"PARAM_VALUE {name}: {err}")
            return
        with self._cond:
            self._param_seq += 1
            self._params[name] = (self._param_seq, ParamValue(now, name, value, int(m.param_type),
                                                              int(m.param_index), int(m.param_count)))
            self._cond.notify_all()

    def _on_autopilot_version(self, m, now: float) -> None:
        with self._cond:
            self._version = AutopilotVersion(now, int(m.capabilities), int(m.flight_sw_version), int(m.vendor_id),
                                             int(m.product_id), int(m.uid))
            self._cond.notify_all()

    _HANDLERS: dict[str, Callable] = {
        "ATTITUDE_QUATERNION": _on_attitude_quaternion,
        "ATTITUDE": _on_attitude,
        "HIGHRES_IMU": _on_highres_imu,
        "LOCAL_POSITION_NED": _on_local_position,
        "EXTENDED_SYS_STATE": _on_extended_sys_state,
        "SYS_STATUS": _on_sys_status,
        "GIMBAL_DEVICE_ATTITUDE_STATUS": _on_gimbal_status,
        "COMMAND_ACK": _on_command_ack,
        "PARAM_VALUE": _on_param_value,
        "AUTOPILOT_VERSION": _on_autopilot_version,
    }

    # ---------------------------------------------------------------- sending
    def send_message(self, msg) -> bool:
        """Send one pymavlink message (signed when signing is on); False (counted) on a socket error."""
        if self._stop.is_set():
            return False
        with self._io_lock:
            try:
                self.conn.mav.send(msg)
                return True
            except Exception as err:  # noqa: BLE001 - OSError, SerialException
                self._count("send_errors", f"send failed: {_one_line(err)}")
                return False

    def set_system_status(self, state: int | str) -> None:
        """Our HEARTBEAT's system_status: a MAV_STATE value or name ('STANDBY', 'ACTIVE', 'CRITICAL', ...)."""
        value = MAV_STATE[state.upper()] if isinstance(state, str) else int(state)
        if value not in MAV_STATE.values():
            raise ValueError(f"not a MAV_STATE: {state!r}")
        self._system_status = value

    def _send_heartbeat(self) -> None:
        self.send_message(self.conn.mav.heartbeat_encode(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, self._system_status))

    def _maybe_request_rates(self) -> None:
        """Once per (re)connection: the configured message rates and, for a gimbal-v2 driver with
        ``take_control``, primary gimbal control. Fire and forget (this thread never waits for
        acks; PX4 acks them and the acks are kept like any other)."""
        if self._rates_requested_for == self._session or self.target_system == 0 or self._heartbeat is None:
            return
        self._rates_requested_for = self._session
        for name, hz in self.cfg.message_rates_hz.items():
            msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
            self._send_command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, _interval_us(hz)), 0)
        g = self.cfg.gimbal
        if getattr(g, "take_control", False):
            self._send_command_long(mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
                                    (self.cfg.source_system, self.cfg.source_component, -1, -1, 0, 0,
                                     g.gimbal_device_id), 0, target_component=g.manager_component)

    def _require_target(self) -> int:
        if self.target_system == 0:
            raise LinkError(f"no autopilot heard on {self.spec.text} yet (call wait_heartbeat first)")
        return self.target_system

    def send_rates_thrust(self, thrust_m_s2: float, omega_B: np.ndarray) -> bool:
        """SET_ATTITUDE_TARGET: body rates Omega_B (3,) rad/s in FLU (sent in FRD) and thrust T
        (m/s^2, mass-normalized along +z_B) as ``MPC_THR_HOVER * T / g`` clipped to [0, 1].
        Non-finite inputs are refused (False, counted ``setpoints_rejected``); LinkError without a
        hover thrust (``read_vehicle_params`` / ``set_hover_thrust``) or before the first heartbeat."""
        if self.hover_thrust is None:
            raise LinkError("no hover thrust: read MPC_THR_HOVER first (read_vehicle_params)")
        tsys = self._require_target()
        w = np.asarray(omega_B, dtype=float).reshape(3)
        T = float(thrust_m_s2)
        if not (math.isfinite(T) and np.all(np.isfinite(w))):
            self._count("setpoints_rejected", "non-finite setpoint refused")
            return False
        w_frd = frames.flu_to_frd(w)
        thrust = frames.thrust_to_normalized(T, self.hover_thrust)
        msg = self.conn.mav.set_attitude_target_encode(
            self._boot_ms(), tsys, self.cfg.target_component, mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE,
            [1.0, 0.0, 0.0, 0.0], float(w_frd[0]), float(w_frd[1]), float(w_frd[2]), thrust)
        ok = self.send_message(msg)
        if ok:
            now = self._now()
            if self._last_setpoint_s is not None:
                self._max_setpoint_gap_s = max(self._max_setpoint_gap_s, now - self._last_setpoint_s)
            self._last_setpoint_s = now
            self._counts["setpoints_sent"] += 1
        return ok

    def setpoint_stats(self, reset: bool = False) -> dict[str, float]:
        """Setpoints sent and the longest gap between two (s) since the start or the last reset."""
        out = {"sent": self._counts["setpoints_sent"], "max_gap_s": self._max_setpoint_gap_s}
        if reset:
            self._max_setpoint_gap_s = 0.0
        return out

    def set_hover_thrust(self, hover_thrust: float) -> None:
        """Override the hover thrust (normalized, in (0, 1))."""
        h = float(hover_thrust)
        if not (math.isfinite(h) and 0.0 < h < 1.0):
            raise LinkError(f"implausible hover thrust {hover_thrust} (MPC_THR_HOVER is in (0, 1))")
        self.hover_thrust = h

    # ---------------------------------------------------------------- commands
    def _send_command_long(self, command: int, params: tuple[float, ...], confirmation: int,
                           target_component: int | None = None) -> bool:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        if len(p) != 7:
            raise ValueError("a COMMAND_LONG has at most 7 parameters")
        return self.send_message(self.conn.mav.command_long_encode(
            self._require_target(), self.cfg.target_component if target_component is None else target_component,
            int(command), confirmation % 256, *p))

    def command(self, command: int, params: tuple[float, ...] = (), timeout_s: float | None = None,
                retries: int | None = None, target_component: int | None = None) -> CommandResult:
        """COMMAND_LONG ``command`` with up to 7 params; wait for its COMMAND_ACK (``timeout_s`` per
        attempt, ``retries`` re-sends with confirmation 1, 2, ...; IN_PROGRESS keeps waiting within
        the total budget). A refusal is a CommandResult, never an exception."""
        timeout = self.cfg.command_timeout_s if timeout_s is None else float(timeout_s)
        tries = 1 + (self.cfg.command_retries if retries is None else int(retries))
        start = self._now()
        budget_end = start + timeout * tries
        with self._cmd_lock:
            for attempt in range(tries):
                with self._cond:
                    seen = self._ack_seq
                self._send_command_long(command, params, attempt, target_component)
                attempt_end = min(self._now() + timeout, budget_end)
                while True:
                    ack = self._wait_for(lambda: self._new_ack(command, seen), attempt_end)
                    if ack is None:
                        break
                    if ack.result == px4.MavResult.IN_PROGRESS:
                        seen = self._acks[int(command)][0]
                        attempt_end = budget_end
                        continue
                    return CommandResult(int(command), ack.result, attempt + 1, self._now() - start)
                if self._now() >= budget_end or self._stop.is_set():
                    break
        return CommandResult(int(command), None, tries, self._now() - start)

    def _new_ack(self, command: int, seen: int) -> CommandAck | None:
        entry = self._acks.get(int(command))
        return entry[1] if entry is not None and entry[0] > seen else None

    def _wait_for(self, predicate, deadline: float):
        """predicate() under the state lock until it returns non-None or the deadline (local clock) passes."""
        with self._cond:
            while True:
                value = predicate()
                if value is not None or self._stop.is_set():
                    return value
                remaining = deadline - self._now()
                if remaining <= 0:
                    return None
                self._cond.wait(min(remaining, 0.1))

    def arm(self, force: bool = False) -> CommandResult:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, px4.FORCE_ARM_DISARM_MAGIC if force else 0.0))

    def disarm(self, force: bool = False) -> CommandResult:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, px4.FORCE_ARM_DISARM_MAGIC if force else 0.0))

    def set_mode(self, mode: px4.Px4Mode | str) -> CommandResult:
        """MAV_CMD_DO_SET_MODE with PX4's custom main / sub mode ('OFFBOARD', 'POSCTL', 'AUTO.LOITER', ...)."""
        m = px4.mode_from_name(mode) if isinstance(mode, str) else mode
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, (px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, m.main, m.sub))

    def takeoff(self, height_m: float | None = None) -> CommandResult:
        """MAV_CMD_NAV_TAKEOFF at the current position. ``height_m`` (above home) is first written to
        MIS_TAKEOFF_ALT, which PX4 uses when the command's altitude (param7, AMSL) is NaN."""
        if height_m is not None:
            h = float(height_m)
            if not (math.isfinite(h) and 0.0 < h < 1000.0):
                raise ValueError(f"takeoff height must be in (0, 1000) m, got {height_m}")
            self.set_param("MIS_TAKEOFF_ALT", h)
        nan = math.nan
        return self.command(mavlink.MAV_CMD_NAV_TAKEOFF, (nan, 0.0, 0.0, nan, nan, nan, nan))

    def land(self) -> CommandResult:
        """MAV_CMD_NAV_LAND at the current position (PX4: AUTO.LAND)."""
        nan = math.nan
        return self.command(mavlink.MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, nan, nan, nan, nan))

    def hold(self) -> CommandResult:
        return self.set_mode(px4.AUTO_LOITER)

    def set_message_interval(self, msg_id: int, rate_hz: float) -> CommandResult:
        """MAV_CMD_SET_MESSAGE_INTERVAL: stream ``msg_id`` at ``rate_hz`` (0 disables it)."""
        return self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (float(msg_id), _interval_us(rate_hz)))

    def request_autopilot_version(self, timeout_s: float | None = None) -> AutopilotVersion:
        """MAV_CMD_REQUEST_MESSAGE(AUTOPILOT_VERSION) and the answer; LinkError if none arrives."""
        before = self._version
        self.command(mavlink.MAV_CMD_REQUEST_MESSAGE, (float(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION),),
                     timeout_s=timeout_s)
        deadline = self._now() + (self.cfg.command_timeout_s if timeout_s is None else timeout_s)
        v = self._wait_for(lambda: self._version if self._version is not before else None, deadline)
        if v is None:
            raise LinkError(f"no AUTOPILOT_VERSION from system {self.target_system}")
        return v

    # ---------------------------------------------------------------- parameters
    def read_param(self, name: str, timeout_s: float | None = None, retries: int | None = None) -> float | int:
        """PARAM_REQUEST_READ ``name`` until its PARAM_VALUE arrives (retries); LinkError if never."""
        if len(name) > 16:
            raise ValueError(f"parameter names have at most 16 characters: {name!r}")
        timeout = self.cfg.param_timeout_s if timeout_s is None else float(timeout_s)
        tries = 1 + (self.cfg.param_retries if retries is None else int(retries))
        with self._cmd_lock:
            for _ in range(tries):
                with self._cond:
                    seen = self._param_seq
                self.send_message(self.conn.mav.param_request_read_encode(
                    self._require_target(), self.cfg.target_component, name.encode("ascii"), -1))
                pv = self._wait_for(lambda: self._new_param(name, seen), self._now() + timeout)
                if pv is not None:
                    return pv.value
                if self._stop.is_set():
                    break
        raise LinkError(f"parameter {name} not received from system {self.target_system} after {tries} request(s)")

    def set_param(self, name: str, value: float | int, param_type: int = px4.PARAM_REAL32,
                  timeout_s: float | None = None, retries: int | None = None) -> float | int:
        """PARAM_SET and wait for the PARAM_VALUE echo; returns the value the vehicle now holds
        (it may differ if the vehicle clamped or refused it); LinkError if no echo."""
        timeout = self.cfg.param_timeout_s if timeout_s is None else float(timeout_s)
        tries = 1 + (self.cfg.param_retries if retries is None else int(retries))
        wire = px4.encode_param(value, param_type) if self.cfg.param_encoding == "bytewise" else float(value)
        with self._cmd_lock:
            for _ in range(tries):
                with self._cond:
                    seen = self._param_seq
                self.send_message(self.conn.mav.param_set_encode(
                    self._require_target(), self.cfg.target_component, name.encode("ascii"), wire, param_type))
                pv = self._wait_for(lambda: self._new_param(name, seen), self._now() + timeout)
                if pv is not None:
                    return pv.value
                if self._stop.is_set():
                    break
        raise LinkError(f"parameter {name} not confirmed by system {self.target_system} after {tries} attempt(s)")

    def _new_param(self, name: str, seen: int) -> ParamValue | None:
        entry = self._params.get(name)
        return entry[1] if entry is not None and entry[0] > seen else None

    def param(self, name: str) -> ParamValue | None:
        """The last PARAM_VALUE received for ``name`` (no request)."""
        with self._cond:
            entry = self._params.get(name)
        return None if entry is None else entry[1]

    def read_vehicle_params(self) -> VehicleParams:
        """Read MPC_THR_HOVER, COM_OF_LOSS_T and COM_OBL_RC_ACT; set the hover thrust."""
        hover = float(self.read_param(px4.MPC_THR_HOVER))
        self.set_hover_thrust(hover)
        vp = VehicleParams(hover, float(self.read_param(px4.COM_OF_LOSS_T)), int(self.read_param(px4.COM_OBL_RC_ACT)))
        self.vehicle_params = vp
        return vp

    # ---------------------------------------------------------------- state
    def wait_heartbeat(self, timeout_s: float) -> Heartbeat:
        """The autopilot's latest heartbeat if the link is alive, else the next one within timeout_s;
        LinkError (one line, naming the connection) if none arrives."""
        deadline = self._now() + float(timeout_s)
        hb = self._wait_for(lambda: self._heartbeat if self._heartbeat is not None and (
            self._now() - self._heartbeat.stamp_s < self.cfg.link_timeout_s) else None, deadline)
        if hb is None:
            raise LinkError(f"no heartbeat from a flight controller on {self.spec.text} within {timeout_s:g} s")
        return hb

    def wait_mode(self, mode: px4.Px4Mode | str, timeout_s: float) -> bool:
        """True once a heartbeat reports ``mode`` (within timeout_s)."""
        m = px4.mode_from_name(mode) if isinstance(mode, str) else mode
        hb = self._wait_for(lambda: self._heartbeat if self._heartbeat is not None and self._heartbeat.mode == m
                            else None, self._now() + float(timeout_s))
        return hb is not None

    def wait_armed(self, armed: bool, timeout_s: float) -> bool:
        hb = self._wait_for(lambda: self._heartbeat if self._heartbeat is not None and self._heartbeat.armed == armed
                            else None, self._now() + float(timeout_s))
        return hb is not None

    def heartbeat(self) -> Heartbeat | None:
        with self._cond:
            return self._heartbeat

    def attitude(self) -> Attitude | None:
        """The newer of the last ATTITUDE_QUATERNION and ATTITUDE."""
        with self._cond:
            a, b = self._att_q, self._att_e
        if a is None or b is None:
            return a or b
        return a if a.stamp_s >= b.stamp_s else b

    def imu(self) -> ImuSample | None:
        with self._cond:
            return self._imu

    def local_position(self) -> LocalPosition | None:
        with self._cond:
            return self._pos

    def landed_state(self) -> LandedState | None:
        with self._cond:
            return self._landed

    def battery(self) -> Battery | None:
        with self._cond:
            return self._battery

    def gimbal_device(self) -> GimbalFeedback | None:
        with self._cond:
            return self._gimbal

    def autopilot_version(self) -> AutopilotVersion | None:
        with self._cond:
            return self._version

    def last_ack(self, command: int) -> CommandAck | None:
        with self._cond:
            entry = self._acks.get(int(command))
        return None if entry is None else entry[1]

    def health(self) -> LinkHealth:
        now = self._now()
        with self._cond:
            hb = self._heartbeat
            age = math.inf if hb is None else max(0.0, now - hb.stamp_s)
            rate = self._hb_meter.rate_hz(now) if age < self.cfg.link_timeout_s else 0.0
            rates = {k: m.rate_hz(now) for k, m in self._meters.items()}
        return LinkHealth(age < self.cfg.link_timeout_s, age, rate, rates)

    def counters(self) -> dict[str, int]:
        """Everything received, sent and rejected: messages, bad_crc, bad_data, unknown_sysid,
        unknown_msgid, implausible, rx_errors, send_errors, setpoints_*; with signing on also
        signed_ok, unsigned, bad_signature, replay, unsigned_allowed."""
        out = dict(self._counts)
        if self._guard is not None:
            out.update(self._guard.counters())
        return out

    @property
    def signing(self) -> SigningGuard | None:
        return self._guard


def _one_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0] if text else ''}".rstrip(": ")


def make_link(cfg: MavlinkLinkConfig, clock: Callable[[], float] = time.time) -> MavlinkLink:
    """Open the configured link (LinkError with a one-line reason if it cannot be opened)."""
    if cfg.kind == "mavlink":
        return MavlinkLink(cfg, clock=clock)
    raise LinkError(f"unknown link kind {cfg.kind!r}")  # pragma: no cover - the config is a Literal
