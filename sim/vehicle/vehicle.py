"""The simulated PX4 vehicle: the RotorPy UAV and its gimbal behind PX4's MAVLink interface.

``SimVehicle`` owns the plant (``sim.quadrotor.QuadrotorPlant``), the pitch gimbal
(``sim.gimbal.GimbalServo``), PX4's rules (``sim.vehicle.commander.Commander``), its own flight in
non-offboard modes (``sim.vehicle.autopilot``) and the PX4 parameters; ``handle(msg, addr)``
answers one MAVLink message, ``step(dt)`` advances the physics, ``send_streams()`` sends the
telemetry that is due. NED/FRD exist only in the message builders and parsers here, through
``uav_agent.mavlink.frames`` (the MAVLink edge); the state is W z-up (ENU), B FLU, wxyz.

Offboard setpoints (PX4 ``mavlink_receiver.cpp``): SET_ATTITUDE_TARGET for this system (or 0)
with the attitude ignored and roll/pitch rates given is a body-rate setpoint (FRD -> FLU; the
normalized thrust -> m/s^2 through the plant's *true* hover thrust: the thrust curve is linear,
T = thrust * T_max); with an attitude it is an attitude setpoint; SET_POSITION_TARGET_LOCAL_NED
(MAV_FRAME_LOCAL_NED) gives position and/or velocity. Each refreshes the offboard signal in any
mode (``Commander.setpoint_received``) and is flown only in OFFBOARD. Ground: flat at
``ground_z_m``; contact stops the vehicle and levels it (the plant runs without ground).
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np

from common.config import GRAVITY_M_S2, VehicleConfig
from common.mathutil import clamp
from common.rotations import quat_from_yaw, quat_to_rot
from sim.config import SimConfig
from sim.gimbal import GimbalServo
from sim.quadrotor import QuadrotorPlant
from sim.scenario import InitialState
from sim.vehicle.autopilot import Navigator, PositionController, Target, yaw_of
from sim.vehicle.commander import Commander
from sim.vehicle.config import Px4ParamsConfig, VehicleSimConfig
from sim.vehicle.endpoint import rx_wall_s
from uav_agent.mavlink import frames, px4
from uav_agent.mavlink._pymavlink import mavlink
from uav_agent.mavlink.gimbal import actuator_to_angle
from uav_agent.mavlink.px4 import MavResult

log = logging.getLogger(__name__)

EARTH_RADIUS_M = 6371000.0
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # v1.15.0 release, PX4's encoding
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT)
SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
           | mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY)
HOLD_MODES = {px4.AUTO_LOITER, px4.POSCTL, px4.ALTCTL, px4.STABILIZED}
ATT_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
POS_IGNORE = 0b111
VEL_IGNORE = 0b111000
YAW_IGNORE = 1024
GIMBAL_DEVICE_ID = 1  # PX4: 1..6 for a gimbal that is not a MAVLink component itself
PARAM_TYPES = {"COM_OBL_RC_ACT": px4.PARAM_INT32}  # the rest are REAL32


@dataclass(frozen=True)
class WorldState:
    """One instant of the simulated world, for frame sinks (camera renderer) and truth.

    t_sim_s: simulated time (s); stamp_s: the wall-clock time it corresponds to (s). UAV:
    p_B_in_W (3,) m, v_B_in_W (3,) m/s, q_W_B (4,) wxyz, omega_B (3,) rad/s FLU; gimbal_angle theta
    (rad) and gimbal_rate (rad/s); UGV: ``ugv`` (``sim.ugv.UGVState``: p_N_in_W, yaw_rad, v_x, a_x,
    omega_z) or None when the vehicle runs without one; armed and the PX4 mode name.
    """

    t_sim_s: float
    stamp_s: float
    p_B_in_W: np.ndarray
    v_B_in_W: np.ndarray
    q_W_B: np.ndarray
    omega_B: np.ndarray
    gimbal_angle: float
    gimbal_rate: float
    ugv: object | None
    armed: bool
    mode: str


class ParamStore:
    """PX4 parameters by name: values (float or int), their MAV_PARAM_TYPE, stable indices.
    PARAM_SET values outside the config's range (``Px4ParamsConfig``; MPC_THR_HOVER PX4's
    [0.1, 0.8]) are refused: the echo then carries the value kept."""

    def __init__(self, values: dict[str, float | int], hover_thrust: float):
        self.values: dict[str, float | int] = {"MPC_THR_HOVER": float(hover_thrust), **values}
        self.names = sorted(self.values)

    def type_of(self, name: str) -> int:
        return PARAM_TYPES.get(name, px4.PARAM_REAL32)

    def __call__(self, name: str) -> float | int:
        return self.values[name]

    def set(self, name: str, value: float | int) -> bool:
        if name not in self.values:
            return False
        if self.type_of(name) == px4.PARAM_REAL32:
            v = float(value)
        elif isinstance(value, float) and not value.is_integer():
            return False
        else:
            v = int(value)
        if name == "MPC_THR_HOVER":
            if not 0.1 <= v <= 0.8:
                return False
        else:
            try:
                Px4ParamsConfig.model_validate({**{k: x for k, x in self.values.items() if k != "MPC_THR_HOVER"}, name: v})
            except ValueError:
                return False
        self.values[name] = v
        return True


class _Stream:
    def __init__(self, rate_hz: float):
        self.default_hz = rate_hz
        self.set_rate(rate_hz)
        self.next_s = 0.0

    def set_rate(self, rate_hz: float) -> None:
        self.period_s = 1.0 / rate_hz if rate_hz > 0 else math.inf

    def due(self, t: float) -> bool:
        if t + 1e-9 < self.next_s:
            return False
        self.next_s = self.next_s + self.period_s if t - self.next_s < self.period_s else t + self.period_s
        return True


class SimVehicle:
    """The PX4-like vehicle (module docstring). ``endpoint``: anything with ``send(msg)`` and a
    pymavlink ``mav`` to encode with (``sim.vehicle.endpoint.MavlinkEndpoint``)."""

    def __init__(self, vehicle: VehicleConfig, sim_cfg: SimConfig, cfg: VehicleSimConfig, init: InitialState,
                 endpoint, wall_clock=time.time):
        self.vehicle_cfg = vehicle
        self.cfg = cfg
        self.endpoint = endpoint
        self.mav = endpoint.mav
        self.sysid = cfg.endpoint.system_id
        self.compid = cfg.endpoint.component_id
        self.t_s = 0.0
        self._wall = wall_clock
        self.t0_wall_s = wall_clock()
        self._t0_wall_boot_s = self.t0_wall_s
        g0 = cfg.ground_z_m
        if cfg.start == "air":
            self.plant = QuadrotorPlant(vehicle.quadrotor, sim_cfg.quadrotor, init.p_B_in_W, init.v_B_in_W, init.q_W_B)
        else:
            p0 = np.array([init.p_B_in_W[0], init.p_B_in_W[1], g0])
            self.plant = QuadrotorPlant(vehicle.quadrotor, sim_cfg.quadrotor, p0, np.zeros(3),
                                        quat_from_yaw(yaw_of(init.q_W_B)))
            self.plant.place(p0, np.zeros(3), quat_from_yaw(yaw_of(init.q_W_B)), np.zeros(3), np.zeros(4))
        self.gimbal = GimbalServo(vehicle.gimbal, sim_cfg.gimbal, init.gimbal_angle_rad)
        self.hover_thrust = self.plant.hover_thrust_m_s2 / self.plant.thrust_max_m_s2  # true MPC_THR_HOVER
        self.params = ParamStore(cfg.params.model_dump(), self.hover_thrust)
        self.commander = Commander(self.params)
        self.navigator = Navigator(self.params, g0)
        self.navigator.set_home(np.array([init.p_B_in_W[0], init.p_B_in_W[1], g0]))
        self.controller = PositionController(cfg.autopilot, vehicle.quadrotor, cfg.params.MPC_TILTMAX_AIR)
        s = self.plant.state
        self.on_ground = s.p_B_in_W[2] <= g0 + 0.02
        if cfg.start == "air":
            self.commander.landed = False
            self.commander.arm(True, 0.0)
            self.commander.set_mode(px4.AUTO_LOITER, 0.0)
        self.commander.landed = self._landed(s)
        self.offboard_sp: tuple | None = None  # ('rates', T, w) | ('attitude', T, q_W_B) | ('posvel', Target)
        self.gimbal_cmd: tuple[str, float] = ("rate", 0.0)
        self.gimbal_primary: tuple[int, int] | None = None
        self.command = (0.0, np.zeros(3))
        self.armed_time_s = 0.0
        self.entered_offboard = False
        self.gimbal_stuck = False  # fault injection (sim.vehicle.faults): the servo ignores its commands
        self._last_sp_wall: float | None = None
        self._gap_max_s = 0.0
        self._flown_mode: px4.Px4Mode | None = None
        self._last_thrust = 0.0
        self._v_prev = s.v_B_in_W.copy()
        self._accel_W = np.zeros(3)
        self.counts: Counter[str] = Counter({k: 0 for k in (
            "setpoints", "setpoints_rejected", "commands", "commands_unsupported", "other_target", "unhandled",
            "hard_landings", "gimbal_not_in_control", "setup_signing_refused", "malformed", "params_refused",
            "setpoints_out_of_envelope")})
        self.streams = {name: _Stream(rate) for name, rate in cfg.streams.model_dump().items()}
        self._builders = {
            "HEARTBEAT": self._heartbeat, "ATTITUDE": self._attitude, "ATTITUDE_QUATERNION": self._attitude_q,
            "HIGHRES_IMU": self._imu, "LOCAL_POSITION_NED": self._local_position,
            "GLOBAL_POSITION_INT": self._global_position, "HOME_POSITION": self._home_position,
            "EXTENDED_SYS_STATE": self._ext_sys_state, "SYS_STATUS": self._sys_status,
            "GIMBAL_DEVICE_ATTITUDE_STATUS": self._gimbal_status, "AUTOPILOT_VERSION": self._autopilot_version,
        }

    # ================================================================ physics
    def _landed(self, s) -> bool:
        return bool(s.p_B_in_W[2] <= self.cfg.ground_z_m + 0.02 and np.linalg.norm(s.v_B_in_W) < self.cfg.landed_speed_m_s)

    @property
    def mode(self) -> px4.Px4Mode:
        return self.commander.mode

    def step(self, dt: float) -> None:
        """One physics step of dt (s): PX4 rules, control, plant, ground, gimbal."""
        s = self.plant.state
        c = self.commander
        c.update(self.t_s, self._landed(s), self.navigator.takeoff_done)
        mode = c.mode
        if mode != self._flown_mode:
            self.navigator.enter(mode, s.p_B_in_W, s.q_W_B)
            if mode == px4.OFFBOARD:
                self.entered_offboard = True
            self._flown_mode = mode
        T, w = self._control(s, mode, dt)
        self.command = (T, w)
        if c.armed:
            self.armed_time_s += dt
        if c.armed or not self.on_ground:
            self.plant.step(T if c.armed else 0.0, w if c.armed else np.zeros(3), dt)
            self._ground_contact()
        s2 = self.plant.state
        self._accel_W = (s2.v_B_in_W - self._v_prev) / dt
        self._v_prev = s2.v_B_in_W.copy()
        self._gimbal_step(dt)
        self.t_s += dt

    def _ground_contact(self) -> None:
        s = self.plant.state
        g0 = self.cfg.ground_z_m
        if s.p_B_in_W[2] < g0:
            if s.v_B_in_W[2] < -2.0:
                self.counts["hard_landings"] += 1
                log.warning("vehicle: hard landing at %.1f m/s", -s.v_B_in_W[2])
            p = s.p_B_in_W.copy()
            p[2] = g0
            self.plant.place(p, np.zeros(3), quat_from_yaw(yaw_of(s.q_W_B)), np.zeros(3))
            self.on_ground = True
        else:
            self.on_ground = s.p_B_in_W[2] <= g0 + 0.02

    def _control(self, s, mode: px4.Px4Mode, dt: float) -> tuple[float, np.ndarray]:
        c = self.commander
        idle = (0.0, np.zeros(3))
        if not c.armed or mode == px4.TERMINATION:
            self.controller.reset()
            return idle
        if mode == px4.OFFBOARD:
            sp = self.offboard_sp
            if sp is None:
                return idle
            if sp[0] == "rates":
                return sp[1], sp[2]
            if sp[0] == "attitude":
                R = quat_to_rot(s.q_W_B)
                return sp[1], self.controller.attitude_rates(R, quat_to_rot(sp[2]))
            return self.controller.control(s.p_B_in_W, s.v_B_in_W, s.q_W_B, sp[1], dt)
        landed = c.landed
        if landed and mode != px4.AUTO_TAKEOFF:
            self.controller.reset()
            return idle  # on the ground: motors at idle until a takeoff
        target = self.navigator.target(mode, s.p_B_in_W)
        return self.controller.control(s.p_B_in_W, s.v_B_in_W, s.q_W_B, target, dt, integrate=not landed)

    def _gimbal_step(self, dt: float) -> None:
        kind, value = self.gimbal_cmd
        if self.gimbal_stuck:  # jammed: stops at once, whatever it is told
            self.gimbal.set_rate(0.0)
            self.gimbal.rate_rad_s = 0.0
        elif kind == "angle":
            self.gimbal.set_rate(self.cfg.gimbal.angle_gain_per_s * (value - self.gimbal.angle_rad))
        else:
            self.gimbal.set_rate(value)
        self.gimbal.step(dt)

    def world_state(self, ugv_state=None) -> WorldState:
        s = self.plant.state
        return WorldState(self.t_s, self.t0_wall_s + self.t_s, s.p_B_in_W, s.v_B_in_W, s.q_W_B, s.omega_B,
                          self.gimbal.angle_rad, self.gimbal.rate_rad_s, ugv_state, self.commander.armed,
                          self.mode.name)

    # ================================================================ incoming MAVLink
    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        ok = target_system in (0, self.sysid) and (target_component is None or target_component in (0, self.compid))
        if not ok:
            self.counts["other_target"] += 1
        return ok

    def handle(self, msg, addr=None) -> None:
        """Answer / apply one accepted MAVLink message."""
        t = msg.get_type()
        h = self._HANDLERS.get(t)
        if h is None:
            if t != "HEARTBEAT":
                self.counts["unhandled"] += 1
            return
        try:
            h(self, msg)
        except Exception as err:  # noqa: BLE001 - a malformed message never stops the vehicle
            self.counts["malformed"] += 1
            log.warning("vehicle: %s from system %d refused: %s", t, msg.get_srcSystem(), err)

    def _on_set_attitude_target(self, m) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        mask = int(m.type_mask)
        attitude = not mask & ATT_IGNORE
        rates = not mask & (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                            | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE)
        used = list(m.q) if attitude else [m.body_roll_rate, m.body_pitch_rate]
        if not mask & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE and not attitude:
            used.append(m.body_yaw_rate)
        if not mask & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
            used.append(m.thrust)
        if not (attitude or rates) or not all(math.isfinite(v) for v in used):
            self.counts["setpoints_rejected"] += 1
            return
        # PX4 leaves the thrust at 0 when THROTTLE_IGNORE is set (zero-initialized setpoint)
        thrust_norm = 0.0 if mask & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE else m.thrust
        T = frames.normalized_to_thrust(thrust_norm, self.hover_thrust)
        if attitude:
            q = np.array(m.q, dtype=float)
            if abs(np.linalg.norm(q) - 1.0) > 0.05:
                self.counts["setpoints_rejected"] += 1
                return
            self.offboard_sp = ("attitude", T, frames.q_ned_frd_to_w_b(q))
        else:
            yaw = 0.0 if mask & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE else m.body_yaw_rate
            w = frames.frd_to_flu([m.body_roll_rate, m.body_pitch_rate, yaw])
            self.offboard_sp = ("rates", T, w)
            # an independent check of the sender's sanitizer: normalized thrust in [0, 1], rates
            # within the airframe's limit (the setpoint is flown as given, as PX4 would)
            r_max = self.vehicle_cfg.quadrotor.body_rate_max_rad_s
            if not 0.0 <= thrust_norm <= 1.0 or float(np.max(np.abs(w))) > r_max * (1.0 + 1e-6):
                self.counts["setpoints_out_of_envelope"] += 1
        self.counts["setpoints"] += 1
        self.commander.setpoint_received(self.t_s)
        self._track_setpoint_gap(rx_wall_s(m))

    def _track_setpoint_gap(self, arrived_s: float | None) -> None:
        """The longest wall-clock gap between two setpoints received in OFFBOARD (``pop_setpoint_gap``),
        from their arrival times (the endpoint's; the handling time for a message without one)."""
        now = arrived_s if arrived_s is not None else self._wall()
        if self.mode.is_offboard and self._last_sp_wall is not None:
            self._gap_max_s = max(self._gap_max_s, now - self._last_sp_wall)
        self._last_sp_wall = now

    def pop_setpoint_gap(self) -> float:
        """The longest gap (s) between OFFBOARD setpoints since the last call; while in OFFBOARD the
        time since the latest setpoint counts too (a stream that stopped is a growing gap)."""
        gap = self._gap_max_s
        if self.mode.is_offboard and self._last_sp_wall is not None:
            gap = max(gap, self._wall() - self._last_sp_wall)
        self._gap_max_s = 0.0
        return gap

    def _on_set_position_target(self, m) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        mask = int(m.type_mask)
        if m.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED or (mask & POS_IGNORE and mask & VEL_IGNORE):
            self.counts["setpoints_rejected"] += 1
            return
        p = np.full(3, math.nan) if mask & POS_IGNORE else frames.ned_to_w([m.x, m.y, m.z])
        v = np.zeros(3) if mask & VEL_IGNORE else frames.ned_to_w([m.vx, m.vy, m.vz])
        if not (np.all(np.isfinite(v)) and (mask & POS_IGNORE or np.all(np.isfinite(p)))):
            self.counts["setpoints_rejected"] += 1
            return
        s = self.plant.state
        yaw = yaw_of(s.q_W_B) if mask & YAW_IGNORE or not math.isfinite(m.yaw) else frames.yaw_ned_to_w(m.yaw)
        prm = self.params
        self.offboard_sp = ("posvel", Target(p, v, yaw, float(prm("MPC_XY_VEL_MAX")), float(prm("MPC_Z_VEL_MAX_UP")),
                                             float(prm("MPC_Z_VEL_MAX_DN"))))
        self.counts["setpoints"] += 1
        self.commander.setpoint_received(self.t_s)

    def _on_command_long(self, m) -> None:
        self._command(m, [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7])

    def _on_command_int(self, m) -> None:
        # x / y are lat / lon * 1e7 (ints); no command handled here uses them
        self._command(m, [m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z])

    def _command(self, m, p: list[float]) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        self.counts["commands"] += 1
        cmd = int(m.command)
        try:
            result = self._execute(cmd, p, m)
        except (ValueError, OverflowError):
            result = MavResult.DENIED
        if result == MavResult.UNSUPPORTED:
            self.counts["commands_unsupported"] += 1
        self.endpoint.send(self.mav.command_ack_encode(cmd, int(result), 0, 0, m.get_srcSystem(), m.get_srcComponent()))

    def _execute(self, cmd: int, p: list[float], m) -> MavResult:
        c, now = self.commander, self.t_s
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            action = round(p[0]) if math.isfinite(p[0]) else -1
            force = math.isfinite(p[1]) and round(p[1]) == px4.FORCE_ARM_DISARM_MAGIC
            if action == 1:
                if c.armed:
                    return MavResult.ACCEPTED
                r = c.arm(force, now)
                if r == MavResult.ACCEPTED:
                    self.navigator.set_home(self.plant.state.p_B_in_W)  # PX4 sets home at arming
                return r
            if action == 0:
                return c.disarm(force, now)
            return MavResult.UNSUPPORTED
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            return self._set_mode(p)
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            alt = p[6]
            if math.isfinite(alt):  # AMSL (PX4); NaN: MIS_TAKEOFF_ALT above home
                h = alt - self.cfg.home.alt_amsl_m - self.navigator.home_p[2] + self.cfg.ground_z_m
                if not 0.0 < h <= 100.0:
                    return MavResult.DENIED
                self.navigator.takeoff_alt_override_m = h
            else:
                self.navigator.takeoff_alt_override_m = None
            r = c.takeoff(now)
            if r == MavResult.ACCEPTED:
                self._flown_mode = None  # re-enter (a new target) even if already taking off
            return r
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            return c.land(now)
        if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return c.set_mode(px4.AUTO_RTL, now)
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(int(p[0]), p[1])
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(int(p[0]))
        if cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self._request_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        if cmd == mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE:
            sysid, compid = p[0], p[1]
            src = (m.get_srcSystem(), m.get_srcComponent())
            if sysid == -2:
                self.gimbal_primary = src
            elif sysid == -3:
                self.gimbal_primary = None
            elif sysid >= 0:
                self.gimbal_primary = (int(sysid), int(compid))
            return MavResult.ACCEPTED
        if cmd == mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW:
            if not self._gimbal_control_ok(m):
                return MavResult.DENIED
            return self._gimbal_command(math.radians(p[0]), math.radians(p[2]))
        if cmd == mavlink.MAV_CMD_DO_SET_ACTUATOR:
            if int(p[6]) != self.cfg.gimbal.actuator_group:
                return MavResult.ACCEPTED  # other outputs: nothing simulated on them
            value = p[self.cfg.gimbal.actuator - 1]
            if math.isfinite(value):
                g = self.vehicle_cfg.gimbal
                self.gimbal_cmd = ("angle", actuator_to_angle(value, g.angle_min, g.angle_max))
            return MavResult.ACCEPTED
        return MavResult.UNSUPPORTED

    def _set_mode(self, p: list[float]) -> MavResult:
        base, main, sub = int(p[0]), int(p[1]), int(p[2])
        c, now = self.commander, self.t_s
        if base & px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            if main == px4.MainMode.POSCTL:
                return c.set_mode(px4.POSCTL, now)
            if main == px4.MainMode.AUTO:
                if sub == 0:
                    sub = px4.AutoSubMode.MISSION
                if sub not in {s.value for s in px4.AutoSubMode}:
                    return MavResult.TEMPORARILY_REJECTED  # PX4: "Unsupported auto mode"
            try:
                px4.MainMode(main)
            except ValueError:
                return MavResult.ACCEPTED  # PX4: no desired state -> not changed -> accepted
            return c.set_mode(px4.Px4Mode(main, sub if main == px4.MainMode.AUTO else 0), now)
        if base & mavlink.MAV_MODE_FLAG_AUTO_ENABLED:
            return c.set_mode(px4.Px4Mode(px4.MainMode.AUTO, px4.AutoSubMode.MISSION), now)
        if base & mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
            if base & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED:
                return c.set_mode(px4.POSCTL, now)
            return c.set_mode(px4.STABILIZED if base & mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED else px4.MANUAL, now)
        return MavResult.ACCEPTED

    def _set_interval(self, msg_id: int, interval_us: float) -> MavResult:
        name = mavlink.mavlink_map[msg_id].msgname if msg_id in mavlink.mavlink_map else None
        stream = self.streams.get(name) if name else None
        if stream is None or not math.isfinite(interval_us):
            return MavResult.DENIED
        if interval_us < 0:
            stream.set_rate(0.0)
        elif interval_us == 0:
            stream.set_rate(stream.default_hz)
        else:
            stream.set_rate(min(1e6 / interval_us, 1000.0))
        stream.next_s = self.t_s
        return MavResult.ACCEPTED

    def _request_message(self, msg_id: int) -> MavResult:
        name = mavlink.mavlink_map[msg_id].msgname if msg_id in mavlink.mavlink_map else None
        builder = self._builders.get(name) if name else None
        if builder is None:
            return MavResult.DENIED
        self.endpoint.send(builder())
        return MavResult.ACCEPTED

    def _gimbal_control_ok(self, m) -> bool:
        if self.gimbal_primary is None or self.gimbal_primary == (m.get_srcSystem(), m.get_srcComponent()):
            return True
        self.counts["gimbal_not_in_control"] += 1
        return False

    def _gimbal_command(self, pitch: float, pitch_rate: float) -> MavResult:
        if math.isfinite(pitch):
            g = self.vehicle_cfg.gimbal
            self.gimbal_cmd = ("angle", clamp(frames.gimbal_angle_from_pitch(pitch), g.angle_min, g.angle_max))
        elif math.isfinite(pitch_rate):
            self.gimbal_cmd = ("rate", pitch_rate)
        return MavResult.ACCEPTED

    def _on_gimbal_pitchyaw(self, m) -> None:
        if not self._for_us(m.target_system, m.target_component) or not self._gimbal_control_ok(m):
            return
        if m.gimbal_device_id not in (0, GIMBAL_DEVICE_ID):
            return
        self._gimbal_command(float(m.pitch), float(m.pitch_rate))

    def _on_param_request_read(self, m) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode("ascii", "replace")
        name = name.rstrip("\x00")
        if m.param_index >= 0:
            if m.param_index < len(self.params.names):
                self._send_param(self.params.names[m.param_index])
        elif name in self.params.values:
            self._send_param(name)
        # PX4 answers nothing for an unknown name

    def _on_param_request_list(self, m) -> None:
        if self._for_us(m.target_system, m.target_component):
            for name in self.params.names:
                self._send_param(name)

    def _on_param_set(self, m) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode("ascii", "replace")
        name = name.rstrip("\x00")
        if name not in self.params.values:
            return
        try:
            value = px4.decode_param(m.param_value, self.params.type_of(name))
        except ValueError:
            return
        if self.params.set(name, value):
            log.info("vehicle: parameter %s = %s", name, value)
        else:
            self.counts["params_refused"] += 1
        self._send_param(name)  # the echo carries the value now held

    def _send_param(self, name: str) -> None:
        ptype = self.params.type_of(name)
        self.endpoint.send(self.mav.param_value_encode(
            name.encode("ascii"), px4.encode_param(self.params(name), ptype), ptype, len(self.params.names),
            self.params.names.index(name)))

    def _on_setup_signing(self, _m) -> None:
        self.counts["setup_signing_refused"] += 1  # keys are never accepted over the network here
        log.warning("vehicle: SETUP_SIGNING refused (configure the key file instead)")

    _HANDLERS = {
        "SET_ATTITUDE_TARGET": _on_set_attitude_target,
        "SET_POSITION_TARGET_LOCAL_NED": _on_set_position_target,
        "COMMAND_LONG": _on_command_long,
        "COMMAND_INT": _on_command_int,
        "GIMBAL_MANAGER_SET_PITCHYAW": _on_gimbal_pitchyaw,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_SET": _on_param_set,
        "SETUP_SIGNING": _on_setup_signing,
    }

    # ================================================================ outgoing MAVLink
    def send_streams(self) -> None:
        """Send every telemetry message whose period has elapsed (simulated time)."""
        for name, stream in self.streams.items():
            if stream.due(self.t_s):
                self.endpoint.send(self._builders[name]())

    def _boot_s(self) -> float:
        """The autopilot's time since boot (s): simulated time, moved on by every re-anchor of the
        real-time loop (``t0_wall_s`` shifts then): it stays on the wall clock, like the stamps of
        the frames and the truth, as a real autopilot's clock never pauses when its host stalls."""
        return self.t0_wall_s - self._t0_wall_boot_s + self.t_s

    def _boot_ms(self) -> int:
        return int(self._boot_s() * 1e3) & 0xFFFFFFFF

    def _heartbeat(self):
        c = self.commander
        mode = c.mode
        base = px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if c.armed:
            base |= px4.MAV_MODE_FLAG_SAFETY_ARMED
        if mode.main in (px4.MainMode.AUTO, px4.MainMode.OFFBOARD):
            base |= (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
                     | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)
        elif mode.main in (px4.MainMode.POSCTL, px4.MainMode.ALTCTL, px4.MainMode.STABILIZED):
            base |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
            if mode.main == px4.MainMode.POSCTL:
                base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        status = mavlink.MAV_STATE_STANDBY
        if c.armed:
            status = mavlink.MAV_STATE_CRITICAL if c.failsafe is not None else mavlink.MAV_STATE_ACTIVE
        if mode == px4.TERMINATION:
            status = mavlink.MAV_STATE_FLIGHT_TERMINATION
        return self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                                         mode.custom_mode, status)

    def _q_ned(self):
        s = self.plant.state
        return s, frames.q_w_b_to_ned_frd(s.q_W_B), frames.flu_to_frd(s.omega_B)

    def _attitude(self):
        s, q, w = self._q_ned()
        roll, pitch, yaw = frames.euler_zyx_from_quat(q)
        return self.mav.attitude_encode(self._boot_ms(), roll, pitch, yaw, *map(float, w))

    def _attitude_q(self):
        s, q, w = self._q_ned()
        return self.mav.attitude_quaternion_encode(self._boot_ms(), *map(float, q), *map(float, w), [0.0] * 4)

    def _imu(self):
        s, _, w = self._q_ned()
        R = quat_to_rot(s.q_W_B)
        f_B = R.T @ (self._accel_W + np.array([0.0, 0.0, GRAVITY_M_S2]))  # specific force, FLU
        if self.on_ground and not self.commander.armed:
            f_B = R.T @ np.array([0.0, 0.0, GRAVITY_M_S2])
        acc = frames.flu_to_frd(f_B)
        mag = frames.flu_to_frd(R.T @ np.array([0.02, 0.21, -0.43]))  # Zurich-like field in ENU, gauss
        alt = self.cfg.home.alt_amsl_m + s.p_B_in_W[2] - self.cfg.ground_z_m
        pressure_hpa = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
        return self.mav.highres_imu_encode(int(self._boot_s() * 1e6), *map(float, acc), *map(float, w), *map(float, mag),
                                           pressure_hpa, 0.0, alt, 25.0, 0x1FFF)

    def _local_position(self):
        s = self.plant.state
        p, v = frames.w_to_ned(s.p_B_in_W), frames.w_to_ned(s.v_B_in_W)
        return self.mav.local_position_ned_encode(self._boot_ms(), *map(float, p), *map(float, v))

    def _lat_lon(self, p_W) -> tuple[int, int]:
        h = self.cfg.home
        lat = h.lat_deg + math.degrees(p_W[1] / EARTH_RADIUS_M)
        lon = h.lon_deg + math.degrees(p_W[0] / (EARTH_RADIUS_M * math.cos(math.radians(h.lat_deg))))
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    def _global_position(self):
        s = self.plant.state
        lat, lon = self._lat_lon(s.p_B_in_W)
        rel = s.p_B_in_W[2] - self.navigator.home_p[2]
        alt = self.cfg.home.alt_amsl_m + s.p_B_in_W[2] - self.cfg.ground_z_m
        v = frames.w_to_ned(s.v_B_in_W)
        hdg = (math.degrees(frames.euler_zyx_from_quat(frames.q_w_b_to_ned_frd(s.q_W_B))[2]) + 360.0) % 360.0
        return self.mav.global_position_int_encode(self._boot_ms(), lat, lon, int(alt * 1e3), int(rel * 1e3),
                                                   *(int(clamp(x * 100.0, -32767, 32767)) for x in v),
                                                   int(hdg * 100) % 36000)

    def _home_position(self):
        hp = self.navigator.home_p
        lat, lon = self._lat_lon(hp)
        alt = self.cfg.home.alt_amsl_m + hp[2] - self.cfg.ground_z_m
        x, y, z = frames.w_to_ned(hp)
        return self.mav.home_position_encode(lat, lon, int(alt * 1e3), x, y, z, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                                             int(self._boot_s() * 1e6))

    def _ext_sys_state(self):
        c = self.commander
        if c.landed:
            state = mavlink.MAV_LANDED_STATE_ON_GROUND
        elif c.mode == px4.AUTO_TAKEOFF:
            state = mavlink.MAV_LANDED_STATE_TAKEOFF
        elif c.mode == px4.AUTO_LAND:
            state = mavlink.MAV_LANDED_STATE_LANDING
        else:
            state = mavlink.MAV_LANDED_STATE_IN_AIR
        return self.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, state)

    def _sys_status(self):
        b = self.cfg.battery
        remaining = max(0.0, 1.0 - self.armed_time_s / b.flight_time_s)
        volts = b.empty_v + (b.full_v - b.empty_v) * remaining
        current = b.hover_current_a * self.command[0] / GRAVITY_M_S2 if self.commander.armed else 0.5
        return self.mav.sys_status_encode(SENSORS, SENSORS, SENSORS, 250, int(volts * 1e3), int(current * 100),
                                          int(round(remaining * 100)), 0, 0, 0, 0, 0, 0)

    def _gimbal_status(self):
        s = self.plant.state
        g = self.vehicle_cfg.gimbal
        theta = self.gimbal.angle_rad
        q = frames.device_q_from_gimbal_angle(theta, s.q_W_B)
        failure = 0
        if theta >= g.angle_max - 1e-6 or theta <= g.angle_min + 1e-6:
            failure |= mavlink.GIMBAL_DEVICE_ERROR_FLAGS_AT_PITCH_LIMIT
        yaw_ned = frames.euler_zyx_from_quat(frames.q_w_b_to_ned_frd(s.q_W_B))[2]
        return self.mav.gimbal_device_attitude_status_encode(
            0, 0, self._boot_ms(), mavlink.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, [float(x) for x in q],
            math.nan, float(self.gimbal.rate_rad_s), math.nan, failure, yaw_ned, math.nan, GIMBAL_DEVICE_ID)

    def _autopilot_version(self):
        return self.mav.autopilot_version_encode(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                 0x26AC, 0x0011, 0xC0FA000000000000 | self.sysid)

    def counters(self) -> dict[str, int]:
        return dict(self.counts)
