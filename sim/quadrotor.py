"""The UAV plant: rotorpy's ``Multirotor`` with ``control_abstraction='cmd_ctbr'``.

This is deliberately *not* the MPC's model: rotorpy integrates rigid-body dynamics with rotor
speeds as states (first-order motor lag ``tau_m``), a body-rate P loop (``k_w``) that turns the
commanded rates into moments, rotor allocation with speed saturation, and aerodynamic wrenches
(parasitic drag, rotor H-force drag, induced inflow, translational lift).

Frames: W world z up; B body FLU (rotorpy's body frame is the same: z up along the thrust).
rotorpy quaternions are **xyzw**; this module's public API uses **wxyz** (``q_W_B``).
Input: mass-normalized collective thrust T (m/s^2) along +z_B and body rates Omega_B (3,) rad/s,
saturated like a flight controller's envelope: each rate to +-body_rate_max, T to [0, T_max].

Integrators (``SimConfig.quadrotor.integrator``), measured on this shared 2-core machine for one
10 ms control step (``python -m sim.quadrotor`` reproduces them): 2 s of random inputs (hover
+-2 m/s^2, rates within +-1 rad/s, held 0.1 s), 3 seeds, rate loop held per 10 ms step as in
rotorpy's ``step``; error = worst final-state error against solve_ivp RK45 at rtol 1e-9 / atol 1e-12:

    ===================================  =========  ======================================
    integrator                           ms / step  error after 2 s: pos m, vel m/s, att deg
    ===================================  =========  ======================================
    solve_ivp RK45 (rotorpy default)     0.9-1.4    2.3e-4, 2.3e-4, 7.6e-4
    solve_ivp RK23                       0.9-1.3    1.8e-3, 1.7e-3, 4.6e-3
    rk4 over rotorpy's _s_dot_fn, 1 sub  0.37       2.1e-3, 2.2e-3, 8.9e-3
    rk4 over RotorpyDerivative, 1 sub    0.07       2.1e-3, 2.2e-3, 8.9e-3
    rk4 over RotorpyDerivative, 2 subs   0.10       1.1e-4, 1.2e-4, 5.0e-4   (default)
    ===================================  =========  ======================================

rotorpy's ``_s_dot_fn`` costs ~110 us per call here (scipy Rotation, dict packing, einsum), so any
integrator over it misses the 0.3 ms budget; ``RotorpyDerivative`` restates the same equations
in scalar code (~8 us, equal to ``_s_dot_fn`` to 1e-12 relative, checked in the tests). The
default (RK4, 2 x 5 ms substeps) is 10x cheaper than rotorpy's default and 2x more accurate.
The default also re-evaluates rotorpy's rate loop (``get_cmd_motor_speeds``) at each substep
(200 Hz), as a flight controller's inner loop runs faster than the 100 Hz command rate.

Body-rate loop (k_w = 25 /s, tau_m = 0.02 s, 200 Hz), 0.5 rad/s roll-rate step at hover: 63 % at
0.049 s, overshoot 5 %, steady state 0.494 rad/s (1.2 % P-loop droop against the rotor-drag
damping moment). k_w = 40 gives 0.035 s with 15 % overshoot; 20 gives 0.058 s.
Whole closed-loop step with a trivial controller (plants + truth + sensors + recording): ~0.2 ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from rotorpy.vehicles.multirotor import Multirotor

from common.config import GRAVITY_M_S2, QuadrotorConfig
from common.mathutil import clip, norm
from common.rotations import quat_wxyz_to_xyzw, quat_xyzw_to_wxyz
from sim.config import QuadrotorPlantConfig


def rotorpy_params(quad: QuadrotorConfig, plant: QuadrotorPlantConfig) -> dict:
    """rotorpy ``quad_params`` dict for the airframe: X configuration, rotor_speed_max from k_eta
    so that the maximum total thrust is thrust_to_weight * m * g."""
    d = plant.arm_length_m
    s = math.sqrt(0.5)
    thrust_max_N = quad.thrust_to_weight * quad.mass_kg * GRAVITY_M_S2
    rotor_speed_max = math.sqrt(thrust_max_N / 4.0 / plant.k_eta_N_per_rad2_s2)
    Ixx, Iyy, Izz = plant.inertia_kg_m2
    return {
        "mass": quad.mass_kg,
        "Ixx": Ixx,
        "Iyy": Iyy,
        "Izz": Izz,
        "Ixy": 0.0,
        "Iyz": 0.0,
        "Ixz": 0.0,
        "num_rotors": 4,
        "rotor_radius": 0.5 * d,
        "rotor_pos": {
            "r1": d * np.array([s, s, 0.0]),
            "r2": d * np.array([s, -s, 0.0]),
            "r3": d * np.array([-s, -s, 0.0]),
            "r4": d * np.array([-s, s, 0.0]),
        },
        "rotor_directions": np.array([1, -1, 1, -1]),
        "rI": np.zeros(3),
        "c_Dx": plant.c_drag_N_per_m2_s2[0],
        "c_Dy": plant.c_drag_N_per_m2_s2[1],
        "c_Dz": plant.c_drag_N_per_m2_s2[2],
        "k_eta": plant.k_eta_N_per_rad2_s2,
        "k_m": plant.k_m_Nm_per_rad2_s2,
        "k_d": plant.k_d_kg_per_rad,
        "k_z": plant.k_z_kg_per_rad,
        "k_h": plant.k_h_kg_per_m,
        "k_flap": 0.0,
        "tau_m": plant.motor_time_constant_s,
        "rotor_speed_min": 0.0,
        "rotor_speed_max": rotor_speed_max,
        "motor_noise_std": 0.0,
        "k_w": plant.rate_gain_per_s,
        "k_v": 10.0,
        "kp_att": 544.0,
        "kd_att": 46.64,
    }


@dataclass
class QuadrotorState:
    """World truth of the UAV: p_B_in_W (3,) m, v_B_in_W (3,) m/s, q_W_B (4,) wxyz,
    omega_B (3,) rad/s body rates in B, rotor_speeds (4,) rad/s, a_B_in_W (3,) m/s^2 mean
    acceleration over the last step (gravity excluded: dv/dt)."""

    p_B_in_W: np.ndarray
    v_B_in_W: np.ndarray
    q_W_B: np.ndarray
    omega_B: np.ndarray
    rotor_speeds: np.ndarray
    a_B_in_W: np.ndarray

    def is_finite(self) -> bool:
        # a sum is non-finite iff a term is (or it overflows, which is divergence too)
        return math.isfinite(
            float(self.p_B_in_W.sum() + self.v_B_in_W.sum() + self.q_W_B.sum() + self.omega_B.sum())
        )


class QuadrotorPlant:
    """rotorpy multirotor in cmd_ctbr with the flight controller's command envelope.

    ``step(thrust_m_s2, omega_B, dt_s)`` saturates the command, runs rotorpy's body-rate loop
    and rotor allocation once (zero-order hold over dt_s, as rotorpy does) and integrates the
    ODE with the configured integrator. ``state`` is the world truth.
    """

    def __init__(
        self,
        quad: QuadrotorConfig,
        plant: QuadrotorPlantConfig,
        p0_in_W: np.ndarray = (0.0, 0.0, 0.0),
        v0_in_W: np.ndarray = (0.0, 0.0, 0.0),
        q0_W_B: np.ndarray = (1.0, 0.0, 0.0, 0.0),
        omega0_B: np.ndarray = (0.0, 0.0, 0.0),
    ):
        self.quad = quad
        self.plant = plant
        self.params = rotorpy_params(quad, plant)
        ig = plant.integrator
        kwargs = {"method": ig.method, "rtol": ig.rtol, "atol": ig.atol} if ig.kind == "solve_ivp" else None
        hover_speed = math.sqrt(quad.mass_kg * GRAVITY_M_S2 / 4.0 / plant.k_eta_N_per_rad2_s2)
        q0 = np.asarray(q0_W_B, dtype=float)
        self._rp_state = {
            "x": np.array(p0_in_W, dtype=float),
            "v": np.array(v0_in_W, dtype=float),
            "q": quat_wxyz_to_xyzw(q0 / np.linalg.norm(q0)),
            "w": np.array(omega0_B, dtype=float),
            "wind": np.zeros(3),
            "rotor_speeds": np.full(4, hover_speed),
        }
        self.vehicle = Multirotor(
            self.params,
            initial_state=self._rp_state,
            control_abstraction="cmd_ctbr",
            aero=plant.aero,
            enable_ground=False,
            integrator_kwargs=kwargs,
        )
        self._deriv = RotorpyDerivative(self.vehicle)
        self.thrust_max_m_s2 = quad.thrust_max_m_s2
        self.t_s = 0.0
        self.last_command = (0.0, np.zeros(3))
        self._a = np.zeros(3)

    @property
    def hover_thrust_m_s2(self) -> float:
        return GRAVITY_M_S2

    @property
    def state(self) -> QuadrotorState:
        """World truth now (a fresh copy)."""
        s = self._rp_state
        return QuadrotorState(
            p_B_in_W=s["x"].copy(),
            v_B_in_W=s["v"].copy(),
            q_W_B=quat_xyzw_to_wxyz(s["q"]),
            omega_B=s["w"].copy(),
            rotor_speeds=s["rotor_speeds"].copy(),
            a_B_in_W=self._a.copy(),
        )

    def place(self, p_B_in_W, v_B_in_W, q_W_B, omega_B, rotor_speeds=None) -> None:
        """Overwrite the rigid-body state (world truth, as in ``state``; rotor speeds kept unless
        given): for a host that models contact (the simulated vehicle's ground) or resets."""
        s = self._rp_state
        q = np.asarray(q_W_B, dtype=float)
        s["x"] = np.array(p_B_in_W, dtype=float)
        s["v"] = np.array(v_B_in_W, dtype=float)
        s["q"] = quat_wxyz_to_xyzw(q / np.linalg.norm(q))
        s["w"] = np.array(omega_B, dtype=float)
        if rotor_speeds is not None:
            s["rotor_speeds"] = np.array(rotor_speeds, dtype=float)

    def saturate(self, thrust_m_s2: float, omega_B: np.ndarray) -> tuple[float, np.ndarray]:
        """The flight controller's envelope: T in [0, T_max] (m/s^2), |Omega_i| <= body_rate_max."""
        w_max = self.quad.body_rate_max_rad_s
        T = min(max(float(thrust_m_s2), 0.0), self.thrust_max_m_s2)
        w = clip(np.asarray(omega_B, dtype=float).reshape(3), -w_max, w_max)
        return T, w

    def step(self, thrust_m_s2: float, omega_B: np.ndarray, dt_s: float) -> QuadrotorState:
        """Advance dt_s (s) holding the saturated (T m/s^2, Omega_B rad/s) command."""
        T, w = self.saturate(thrust_m_s2, omega_B)
        if not (math.isfinite(T) and np.isfinite(w).all()):
            T, w = self.hover_thrust_m_s2, np.zeros(3)
        self.last_command = (T, w)
        control = {"cmd_thrust": T * self.quad.mass_kg, "cmd_w": w}
        v_before = self._rp_state["v"].copy()
        if self.plant.integrator.kind == "solve_ivp":
            new = self.vehicle.step(self._rp_state, control, dt_s)
        else:
            new = self._rk4_step(self._rp_state, control, dt_s, self.plant.integrator.substeps)
        self._rp_state = new
        self._a = (new["v"] - v_before) / dt_s
        self.t_s += dt_s
        return self.state

    def _rk4_step(self, state: dict, control: dict, dt_s: float, substeps: int) -> dict:
        """Fixed-step RK4 of rotorpy's ODE. The motor-speed command comes from rotorpy's own
        ``get_cmd_motor_speeds`` (rate loop + allocation), re-evaluated at every substep when
        ``rate_loop_per_substep`` (a flight controller's rate loop runs faster than 100 Hz),
        else held over dt_s as rotorpy's ``step`` does."""
        veh = self.vehicle
        ig = self.plant.integrator
        f = veh._s_dot_fn if ig.kind == "rk4_rotorpy" else self._deriv
        s = Multirotor._pack_state(state)
        h = dt_s / substeps
        cmd = None
        for _ in range(substeps):
            if cmd is None or ig.rate_loop_per_substep:
                st = state if cmd is None else Multirotor._unpack_state(s)
                cmd = clip(veh.get_cmd_motor_speeds(st, control), veh.rotor_speed_min, veh.rotor_speed_max)
            k1 = f(0.0, s, cmd)
            k2 = f(0.0, s + 0.5 * h * k1, cmd)
            k3 = f(0.0, s + 0.5 * h * k2, cmd)
            k4 = f(0.0, s + h * k3, cmd)
            s = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            s[6:10] /= norm(s[6:10])
        out = Multirotor._unpack_state(s)
        out["rotor_speeds"] = clip(out["rotor_speeds"], veh.rotor_speed_min, veh.rotor_speed_max)
        return out


class RotorpyDerivative:
    """rotorpy's ``Multirotor._s_dot_fn`` restated with scalar arithmetic (13x faster: ~8 us
    instead of ~110 us per call here). Same state layout, same equations, same constants read
    from the ``Multirotor`` instance; ``tests/sim/test_quadrotor_plant.py`` checks it against
    ``_s_dot_fn`` on random states to 1e-12 relative. Ground contact is not modelled (the
    simulator runs rotorpy with ``enable_ground=False``).

    State s (20,): x (3), v (3), q xyzw (4), w (3), wind (3), rotor_speeds (4).
    """

    def __init__(self, veh: Multirotor):
        if veh.num_rotors != 4:
            raise ValueError("RotorpyDerivative is written for 4 rotors")
        self.r = [tuple(float(c) for c in row) for row in veh.rotor_geometry]
        self.k_eta, self.k_m, self.k_h, self.k_flap = veh.k_eta, veh.k_m, veh.k_h, veh.k_flap
        self.k_d, self.k_z = veh.k_d, veh.k_z
        self.c_D = (veh.c_Dx, veh.c_Dy, veh.c_Dz)
        self.I = veh.inertia.tolist()
        self.I_inv = veh.inv_inertia.tolist()
        self.mass, self.g = veh.mass, veh.g
        self.inv_tau = 1.0 / veh.tau_m
        self.dirs = [float(d) for d in veh.rotor_dir]
        self.aero = bool(veh.aero)

    def __call__(self, t: float, s: np.ndarray, cmd_rotor_speeds: np.ndarray) -> np.ndarray:
        s = s.tolist()
        cmd = cmd_rotor_speeds.tolist()
        vx, vy, vz = s[3], s[4], s[5]
        qx, qy, qz, qw = s[6], s[7], s[8], s[9]
        wx, wy, wz = s[10], s[11], s[12]
        # R_W_B from the normalized quaternion (scipy's Rotation.from_quat normalizes)
        n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        x, y, z, w = qx / n, qy / n, qz / n, qw / n
        R00, R01, R02 = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
        R10, R11, R12 = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
        R20, R21, R22 = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
        # body airspeed R^T (v - wind)
        ux, uy, uz = vx - s[13], vy - s[14], vz - s[15]
        ax = R00 * ux + R10 * uy + R20 * uz
        ay = R01 * ux + R11 * uy + R21 * uz
        az = R02 * ux + R12 * uy + R22 * uz
        Fx = Fy = Fz = Mx = My = Mz = 0.0
        aero = self.aero
        for i in range(4):
            rx, ry, rz = self.r[i]
            o = s[16 + i]
            # local airspeed at the hub: v_a + w x r
            lx = ax + wy * rz - wz * ry
            ly = ay + wz * rx - wx * rz
            lz = az + wx * ry - wy * rx
            o2 = o * o
            fz = self.k_eta * o2
            if aero:
                fx = -o * self.k_d * lx
                fy = -o * self.k_d * ly
                fz += -o * self.k_z * lz + self.k_h * (lx * lx + ly * ly)
                Mx += -self.k_flap * o * ly
                My += self.k_flap * o * lx
            else:
                fx = fy = 0.0
            Fx += fx
            Fy += fy
            Fz += fz
            Mx += ry * fz - rz * fy
            My += rz * fx - rx * fz
            Mz += rx * fy - ry * fx + self.dirs[i] * self.k_m * o2
        if aero:  # parasitic drag at the CoM
            sp = math.sqrt(ax * ax + ay * ay + az * az)
            Fx -= sp * self.c_D[0] * ax
            Fy -= sp * self.c_D[1] * ay
            Fz -= sp * self.c_D[2] * az
        m, I, Ii = self.mass, self.I, self.I_inv
        hx = I[0][0] * wx + I[0][1] * wy + I[0][2] * wz
        hy = I[1][0] * wx + I[1][1] * wy + I[1][2] * wz
        hz = I[2][0] * wx + I[2][1] * wy + I[2][2] * wz
        tx, ty, tz = Mx - (wy * hz - wz * hy), My - (wz * hx - wx * hz), Mz - (wx * hy - wy * hx)
        it = self.inv_tau
        return np.array(
            [
                vx,
                vy,
                vz,
                (R00 * Fx + R01 * Fy + R02 * Fz) / m,
                (R10 * Fx + R11 * Fy + R12 * Fz) / m,
                (R20 * Fx + R21 * Fy + R22 * Fz) / m - self.g,
                0.5 * (qw * wx - qz * wy + qy * wz),
                0.5 * (qz * wx + qw * wy - qx * wz),
                0.5 * (-qy * wx + qx * wy + qw * wz),
                0.5 * (-qx * wx - qy * wy - qz * wz),
                Ii[0][0] * tx + Ii[0][1] * ty + Ii[0][2] * tz,
                Ii[1][0] * tx + Ii[1][1] * ty + Ii[1][2] * tz,
                Ii[2][0] * tx + Ii[2][1] * ty + Ii[2][2] * tz,
                0.0,
                0.0,
                0.0,
                (cmd[0] - s[16]) * it,
                (cmd[1] - s[17]) * it,
                (cmd[2] - s[18]) * it,
                (cmd[3] - s[19]) * it,
            ]
        )


# ------------------------------------------------------------------ measurement (python -m sim.quadrotor)


def _random_inputs(rng: np.random.Generator, n_steps: int, hold_steps: int, hover: float) -> np.ndarray:
    """(n_steps, 4) random [T, wx, wy, wz]: T = hover +- 2 m/s^2, rates within +-1 rad/s (x, y)
    and +-0.5 rad/s (z), each held for hold_steps."""
    n_holds = -(-n_steps // hold_steps)
    u = np.column_stack(
        [
            hover + rng.uniform(-2.0, 2.0, n_holds),
            rng.uniform(-1.0, 1.0, n_holds),
            rng.uniform(-1.0, 1.0, n_holds),
            rng.uniform(-0.5, 0.5, n_holds),
        ]
    )
    return np.repeat(u, hold_steps, axis=0)[:n_steps]


def measure_integrators(duration_s: float = 2.0, dt_s: float = 0.01, seeds: int = 3) -> list[dict]:
    """Cost (ms per dt_s step) and final-state error after duration_s against a tight RK45."""
    import time

    from common.config import QuadrotorConfig
    from sim.config import IntegratorConfig

    quad = QuadrotorConfig()
    base = QuadrotorPlantConfig()
    # the reference holds the rate loop over the physics step as rotorpy's step does, so every
    # candidate below integrates the same ODE
    ref_ig = IntegratorConfig(kind="solve_ivp", method="RK45", rtol=1e-9, atol=1e-12)
    held = {"rate_loop_per_substep": False}
    candidates = {
        "solve_ivp RK45 (rotorpy default)": IntegratorConfig(kind="solve_ivp", method="RK45", rtol=1e-3, atol=1e-6),
        "solve_ivp RK23": IntegratorConfig(kind="solve_ivp", method="RK23", rtol=1e-3, atol=1e-6),
        "rk4_rotorpy 1 substep": IntegratorConfig(kind="rk4_rotorpy", substeps=1, **held),
        "rk4 1 substep": IntegratorConfig(kind="rk4", substeps=1, **held),
        "rk4 2 substeps": IntegratorConfig(kind="rk4", substeps=2, **held),
    }
    n = int(round(duration_s / dt_s))

    def run(ig: IntegratorConfig, u: np.ndarray) -> tuple[QuadrotorState, float]:
        p = QuadrotorPlant(quad, base.model_copy(update={"integrator": ig}), p0_in_W=(0.0, 0.0, 10.0))
        t0 = time.perf_counter()
        for k in range(n):
            p.step(u[k, 0], u[k, 1:], dt_s)
        return p.state, (time.perf_counter() - t0) / n * 1e3

    rows = []
    refs, inputs = [], []
    for seed in range(seeds):
        u = _random_inputs(np.random.default_rng(seed), n, 10, GRAVITY_M_S2)
        inputs.append(u)
        refs.append(run(ref_ig, u)[0])
    for name, ig in candidates.items():
        ms, ep, ev, ea = [], [], [], []
        for u, ref in zip(inputs, refs):
            st, cost = run(ig, u)
            ms.append(cost)
            ep.append(np.linalg.norm(st.p_B_in_W - ref.p_B_in_W))
            ev.append(np.linalg.norm(st.v_B_in_W - ref.v_B_in_W))
            dq = abs(float(np.dot(st.q_W_B, ref.q_W_B)))
            ea.append(math.degrees(2.0 * math.acos(min(1.0, dq))))
        rows.append(
            {
                "integrator": name,
                "ms_per_step": float(np.median(ms)),
                "pos_err_m": float(np.max(ep)),
                "vel_err_m_s": float(np.max(ev)),
                "att_err_deg": float(np.max(ea)),
            }
        )
    return rows


def measure_rate_loop(dt_s: float = 0.01, step_rad_s: float = 0.5, axis: int = 0) -> dict:
    """Response of the body rate to a step command at hover: 63 % rise time (s) and overshoot."""
    quad = QuadrotorConfig()
    p = QuadrotorPlant(quad, QuadrotorPlantConfig(), p0_in_W=(0.0, 0.0, 10.0))
    cmd = np.zeros(3)
    cmd[axis] = step_rad_s
    ts, ws = [0.0], [0.0]
    for k in range(60):
        st = p.step(GRAVITY_M_S2, cmd, dt_s)
        ts.append((k + 1) * dt_s)
        ws.append(st.omega_B[axis])
    ws = np.array(ws)
    ts = np.array(ts)
    i63 = int(np.argmax(ws >= 0.632 * step_rad_s))
    # linear interpolation of the 63 % crossing
    t63 = ts[i63 - 1] + (0.632 * step_rad_s - ws[i63 - 1]) / (ws[i63] - ws[i63 - 1]) * dt_s
    return {
        "time_constant_s": float(t63),
        "overshoot_frac": float(ws.max() / step_rad_s - 1.0),
        "final_rad_s": float(ws[-1]),
    }


if __name__ == "__main__":
    import json

    print(json.dumps({"rate_loop": measure_rate_loop(), "integrators": measure_integrators()}, indent=1))
