"""Simulator configuration (``configs/sim.yaml``): rates, UAV plant parameters and integrator,
gimbal servo, sensor noise and latency, UGV-motion messages, wheel-encoder noise, trial limits,
the camera renderer (``render:``, ``RenderConfig``).

Every constant of ``sim/`` lives here; the robots' geometry and envelope live in
``common.config.VehicleConfig`` (``configs/vehicle.yaml``). Units are in the field names; angles
are in degrees at this edge (``*_deg``) and converted by properties.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

from pydantic import ConfigDict, Field, model_validator

from common.config import StrictModel, load_config


class RatesConfig(StrictModel):
    """Loop rates. The physics step must divide the controller period."""

    controller_hz: float = Field(100.0, gt=0.0, description="controller calls per simulated second")
    ugv_motion_hz: float = Field(50.0, gt=0.0, description="UGV (v_x, a_x, omega_z) messages")
    physics_dt_s: float = Field(0.01, gt=0.0, description="plant step (UGV, gimbal, quadrotor call)")

    @model_validator(mode="after")
    def _check_divides(self) -> "RatesConfig":
        n = self.controller_period_s / self.physics_dt_s
        if abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise ValueError("physics_dt_s must divide the controller period 1/controller_hz")
        return self

    @property
    def controller_period_s(self) -> float:
        return 1.0 / self.controller_hz

    @property
    def physics_substeps(self) -> int:
        return int(round(self.controller_period_s / self.physics_dt_s))


class IntegratorConfig(StrictModel):
    """How the rotorpy multirotor ODE is integrated over one physics step.

    ``rk4``: fixed-step classical RK4 with ``substeps`` steps per physics step over
    ``sim.quadrotor.RotorpyDerivative`` (rotorpy's ``_s_dot_fn`` restated in scalar code, checked
    equal to it in the tests); ``rk4_rotorpy``: the same over rotorpy's own ``_s_dot_fn`` (slow);
    ``solve_ivp``: rotorpy's own ``Multirotor.step`` (scipy ``solve_ivp`` with ``method``,
    ``rtol``, ``atol``; rotorpy's default is RK45 with scipy's default tolerances 1e-3 / 1e-6).
    Measured cost and accuracy of each: ``sim/quadrotor.py``'s docstring.
    """

    kind: Literal["rk4", "rk4_rotorpy", "solve_ivp"] = "rk4"
    substeps: int = Field(2, ge=1, description="RK4 steps per physics step")
    rate_loop_per_substep: bool = Field(
        True, description="re-evaluate rotorpy's body-rate loop at each RK4 substep (rk4 kinds only)"
    )
    method: Literal["RK45", "RK23", "DOP853", "LSODA", "Radau", "BDF"] = "RK45"
    rtol: float = Field(1e-3, gt=0.0)
    atol: float = Field(1e-6, gt=0.0)


class QuadrotorPlantConfig(StrictModel):
    """rotorpy ``Multirotor`` parameters for the paper's 2 kg, thrust-to-weight 2.5 quadrotor.

    Mass and thrust-to-weight come from ``VehicleConfig.quadrotor``; the maximum rotor speed is
    derived from them and ``k_eta`` (so that 4 k_eta w_max^2 = T/W * m g). Values are scaled from
    rotorpy's Hummingbird (0.5 kg, 0.17 m arms) to a 0.25 m-arm, 2 kg frame (inertia ~ m d^2).
    """

    arm_length_m: float = Field(0.25, gt=0.0, description="CoM to rotor hub, X configuration")
    inertia_kg_m2: tuple[float, float, float] = Field((0.030, 0.030, 0.055), description="Ixx, Iyy, Izz")
    k_eta_N_per_rad2_s2: float = Field(2.0e-5, gt=0.0, description="rotor thrust coefficient")
    k_m_Nm_per_rad2_s2: float = Field(4.9e-7, gt=0.0, description="rotor yaw-moment coefficient")
    k_d_kg_per_rad: float = Field(1.0e-4, ge=0.0, description="rotor (H-force) drag")
    k_z_kg_per_rad: float = Field(1.5e-4, ge=0.0, description="induced inflow")
    k_h_kg_per_m: float = Field(1.0e-3, ge=0.0, description="translational lift")
    c_drag_N_per_m2_s2: tuple[float, float, float] = Field(
        (1.1e-2, 1.1e-2, 2.2e-2), description="parasitic drag c_Dx, c_Dy, c_Dz (body axes)"
    )
    motor_time_constant_s: float = Field(0.02, gt=0.0, description="rotorpy tau_m")
    rate_gain_per_s: float = Field(25.0, gt=0.0, description="rotorpy k_w: body-rate P gain of cmd_ctbr")
    aero: bool = Field(True, description="rotorpy aerodynamic wrenches (drag, rotor drag, lift)")
    integrator: IntegratorConfig = IntegratorConfig()


class GimbalServoConfig(StrictModel):
    """Pitch servo dynamics; range and rate limits come from ``VehicleConfig.gimbal``."""

    time_constant_s: float = Field(0.03, gt=0.0, description="first-order lag of the angle rate")


class MeasurementNoiseConfig(StrictModel):
    """What the controller receives: white Gaussian noise (1 sigma) and a pure delay per channel.

    Defaults are close to the paper's 3.4 cm pose RMSE (0.02 m per axis -> ~3.5 cm 3-D).
    Latencies are rounded to whole controller periods.
    """

    position_sigma_m: float = Field(0.02, ge=0.0, description="per axis, p_B_in_N")
    velocity_sigma_m_s: float = Field(0.05, ge=0.0, description="per axis, v_B_in_N")
    attitude_sigma_deg: float = Field(0.3, ge=0.0, description="per axis, small rotation on q_N_B")
    image_sigma_px: float = Field(1.0, ge=0.0, description="per axis, u_I and v_I")
    gimbal_sigma_deg: float = Field(0.2, ge=0.0, description="gimbal angle reading")
    pose_latency_s: float = Field(0.02, ge=0.0, description="p, v, q of the relative state")
    image_latency_s: float = Field(0.02, ge=0.0, description="u_I, v_I and the visibility flag")
    gimbal_latency_s: float = Field(0.0, ge=0.0, description="gimbal angle reading")

    @property
    def attitude_sigma_rad(self) -> float:
        return math.radians(self.attitude_sigma_deg)

    @property
    def gimbal_sigma_rad(self) -> float:
        return math.radians(self.gimbal_sigma_deg)


class UGVMotionNoiseConfig(StrictModel):
    """UGV (v_x, a_x, omega_z) messages as the controller receives them.

    ``source: truth``: the plant's truth plus white noise (the ``*_sigma`` fields).
    ``source: odometry``: the UGV agent's estimator (``ugv_agent.odometry.DiffDriveOdometry``) on
    the simulated wheel encoders, as on the robot (its own quantization noise and filter lag; the
    sigmas are not used); the estimator runs for ``odometry_preroll_s`` on the initial motion
    before t = 0, as the agent would have been running before the trial."""

    source: Literal["truth", "odometry"] = Field("truth", description="what the messages carry (see above)")
    odometry_preroll_s: float = Field(1.0, ge=0.0, description="estimator run-in before t = 0 (odometry source)")
    v_x_sigma_m_s: float = Field(0.02, ge=0.0)
    a_x_sigma_m_s2: float = Field(0.1, ge=0.0)
    omega_z_sigma_rad_s: float = Field(0.01, ge=0.0)
    latency_s: float = Field(0.02, ge=0.0, description="delivery delay, rounded to controller periods")
    history_s: float = Field(1.0, gt=0.0, description="length of Observation.ugv_history")


class EncoderNoiseConfig(StrictModel):
    """Wheel encoders: per-read tick jitter (non-accumulating) and wheel slip (accumulating)."""

    tick_jitter_sigma: float = Field(0.5, ge=0.0, description="ticks, 1 sigma, added at each read")
    slip_sigma: float = Field(0.002, ge=0.0, description="relative error of each wheel-angle increment")


class AutopilotSensorConfig(StrictModel):
    """What the autopilot reports with ``tags`` perception (its attitude estimate and gyro), as
    the UAV agent reads it over MAVLink: white noise on roll/pitch/yaw of q_W_B and on the body
    rates, a pure delay, at the controller rate. PX4's EKF2 attitude is good to a few tenths of a
    degree in roll and pitch; its yaw in W says nothing about N (the estimator ignores it)."""

    attitude_sigma_deg: float = Field(0.3, ge=0.0, le=10.0, description="per axis, small rotation on q_W_B")
    rate_sigma_rad_s: float = Field(0.005, ge=0.0, le=1.0, description="per axis, body rates")
    latency_s: float = Field(0.01, ge=0.0, le=0.5, description="delay, rounded to controller periods")

    @property
    def attitude_sigma_rad(self) -> float:
        return math.radians(self.attitude_sigma_deg)


class TrialLimitsConfig(StrictModel):
    """When a trial ends early."""

    out_of_range_m: float = Field(5.0, gt=0.0, description="horizontal UAV-UGV distance")
    min_height_m: float = Field(0.0, description="UAV below this world height: crashed")


# ------------------------------------------------------------------------------------ renderer


class _FiniteModel(StrictModel):
    """A StrictModel whose floats must be finite (inf / NaN are errors)."""

    model_config = ConfigDict(allow_inf_nan=False)


class ExposureConfig(_FiniteModel):
    """Exposure time (sets the motion-blur length) and the brightness gain's changes over time:
    gain(t) = gain * exp(drift(t) + step(t)), drift an Ornstein-Uhlenbeck process in log units
    (slow auto-exposure wander), step a level redrawn ~ N(0, step_sigma) at Poisson events
    (sudden exposure changes)."""

    exposure_time_s: float = Field(0.004, gt=0.0, le=0.1, description="shutter time, s")
    gain: float = Field(1.0, gt=0.0, le=16.0, description="nominal gain: output DN per scene DN")
    drift_sigma: float = Field(0.08, ge=0.0, le=2.0, description="stationary 1 sigma of the log-gain drift")
    drift_time_constant_s: float = Field(4.0, gt=0.0, le=3600.0, description="correlation time of the drift")
    step_rate_hz: float = Field(0.05, ge=0.0, le=100.0, description="mean rate of exposure steps (Poisson)")
    step_sigma: float = Field(0.25, ge=0.0, le=2.0, description="1 sigma of the log-gain level after a step")


class SensorNoiseConfig(_FiniteModel):
    """Per-pixel noise in output DN (8-bit): sigma^2 = read_sigma_dn^2 + shot_dn * I, I the
    pixel's signal after the gain (DN); saturated pixels (255) carry none."""

    read_sigma_dn: float = Field(1.5, ge=0.0, le=64.0, description="Gaussian read noise, DN, 1 sigma")
    shot_dn: float = Field(0.06, ge=0.0, le=16.0, description="shot-noise variance per DN of signal, DN")
    bank_frames: int = Field(4, ge=2, le=32, description="frames of N(0,1) drawn once; each frame takes a random window")


class MotionBlurConfig(_FiniteModel):
    """Line-kernel blur along each layer's image motion during the exposure (length = image
    speed x exposure time); the ground and the UGV get their own streak (relative motion)."""

    enabled: bool = True
    min_length_px: float = Field(0.5, ge=0.0, le=64.0, description="shorter streaks are not blurred, px")
    max_length_px: float = Field(64.0, gt=0.0, le=512.0, description="streaks are capped at this length, px")


class OpticsConfig(_FiniteModel):
    """Lens blur (Gaussian PSF) and texture filtering."""

    psf_sigma_px: float = Field(0.5, ge=0.0, le=8.0, description="Gaussian PSF 1 sigma, px; 0 = off")
    mip_bias: float = Field(0.0, ge=-4.0, le=4.0, description="texture pyramid level offset, octaves (+ = blurrier)")
    ugv_supersample: int = Field(
        2, ge=1, le=4, description="the UGV (and its print) is sampled on an S x S grid of sub-pixels, each at "
        "the mip level of its own footprint, and box-averaged to the pixel: the pixel integrates over its "
        "area as a sensor does, instead of one bilinear sample of a level as coarse as the pixel (1 = off)")
    ugv_supersample_min_footprint_m: float = Field(
        0.01, ge=0.0, le=10.0, allow_inf_nan=False,
        description="... where a pixel covers at least this much of the print (m, the median over the UGV): "
        "nearer, a tag's cells span many px and the coarser sampling's extra blur (~0.2 px) is lost in "
        "the PSF, while the cost (S^2 x the UGV's box) grows")


class GroundConfig(_FiniteModel):
    """The ground (plane z = 0 of W): a procedural, seamlessly tiling texture of fractal noise
    (no periodic pattern within a tile), two materials with irregular borders, fine grain, and
    dark seams. DN are scene brightness at gain 1."""

    tile_px: int = Field(2048, ge=256, le=8192, description="tile side, px (a power of two)")
    m_per_px: float = Field(0.01, gt=0.0, le=0.2, description="ground texel size, m")
    mean_dn: float = Field(115.0, ge=0.0, le=255.0)
    structure_dn: float = Field(18.0, ge=0.0, le=128.0, description="1 sigma of the fractal structure")
    structure_scale_m: float = Field(2.0, gt=0.0, le=50.0, description="largest scale of the structure, m")
    material_dn: float = Field(22.0, ge=0.0, le=128.0, description="brightness step between the two materials")
    material_scale_m: float = Field(3.0, gt=0.0, le=50.0, description="size of the material regions, m")
    grain_dn: float = Field(6.0, ge=0.0, le=64.0, description="1 sigma of the fine grain")
    grain_scale_m: float = Field(0.015, gt=0.0, le=1.0, description="grain correlation length, m")
    seams_per_100m2: float = Field(4.0, ge=0.0, le=100.0, description="dark cracks / tar seams")

    @model_validator(mode="after")
    def _check_tile(self) -> "GroundConfig":
        if self.tile_px & (self.tile_px - 1):
            raise ValueError("tile_px must be a power of two")
        return self


class ClutterConfig(_FiniteModel):
    """Static flat objects on the ground (in W, drawn into the ground tile): boxes, plates, discs,
    paint markings, and decoys (black-bordered squares with random bits, at least 8 bits from
    every Tag36h11 code in every rotation: they never decode as a tag). Distractors for the
    detector."""

    per_100m2: float = Field(5.0, ge=0.0, le=200.0, description="objects per 100 m^2 of ground")
    size_m: tuple[float, float] = Field((0.15, 0.9), description="min, max object size, m")
    decoy_fraction: float = Field(0.2, ge=0.0, le=1.0, description="share of decoys among the objects")

    @model_validator(mode="after")
    def _check_size(self) -> "ClutterConfig":
        lo, hi = self.size_m
        if not 0.0 < lo <= hi <= 10.0:
            raise ValueError("size_m must be 0 < min <= max <= 10")
        return self


class UGVAppearanceConfig(_FiniteModel):
    """The UGV as the camera sees it: a dark top plate centred on N's origin (x_N forward) with
    the bundle texture on it; the bundle's print (0 black .. 255 white) maps to these DN."""

    plate_size_m: tuple[float, float] = Field((0.9, 0.7), description="plate length along x_N, width along y_N, m")
    plate_dn: float = Field(50.0, ge=0.0, le=255.0)
    bundle_black_dn: float = Field(22.0, ge=0.0, le=255.0, description="printed black (~5 % reflectance)")
    bundle_white_dn: float = Field(205.0, ge=0.0, le=255.0, description="printed white (~80 % reflectance)")

    @model_validator(mode="after")
    def _check_plate(self) -> "UGVAppearanceConfig":
        if not all(0.0 < v <= 20.0 for v in self.plate_size_m):
            raise ValueError("plate_size_m must be in (0, 20] m")
        return self


class SkyConfig(_FiniteModel):
    """Sky above the horizon (brightness by elevation) and aerial haze over the distant ground:
    alpha = 1 - exp(-(d - haze_start_m) / haze_visibility_m) beyond haze_start_m."""

    horizon_dn: float = Field(225.0, ge=0.0, le=255.0)
    zenith_dn: float = Field(180.0, ge=0.0, le=255.0)
    gradient_elevation_deg: float = Field(
        15.0, gt=0.0, le=90.0, description="elevation over which the sky goes 63 % of the way to zenith_dn"
    )
    haze_start_m: float = Field(25.0, ge=0.0, le=10000.0)
    haze_visibility_m: float = Field(300.0, gt=0.0, le=100000.0)


class RenderConfig(_FiniteModel):
    """``render:`` — the simulated camera (``sim/render``): frame rate and latency, exposure,
    noise, blur, optics, and the scene (ground, clutter, UGV, sky), all deterministic from
    ``scene_seed`` (scene) and the renderer's rng (noise, exposure changes)."""

    rate_hz: float = Field(30.0, gt=0.0, le=1000.0, description="frames per simulated second (on average)")
    latency_s: float = Field(0.03, ge=0.0, le=2.0, description="capture (mid-exposure) -> delivery, s")
    latency_jitter_s: float = Field(0.0, ge=0.0, le=1.0, description="uniform +- jitter on the latency, s")
    encoding: Literal["mono8", "bgr8"] = Field("mono8", description="output image format")
    scene_seed: int = Field(0, ge=0, description="seed of the ground and clutter")
    map_step_px: Literal[1, 4, 8, 16] = Field(
        8, description="coarse grid (px) of the ground's texture map, haze and sky (interpolated; the UGV is "
        "always mapped per pixel); 1 = ground per pixel too, with the haze on an 8 px grid"
    )
    ground_downsample: Literal[1, 2] = Field(
        2, description="render the ground, haze and sky at 1/N resolution and upsample (the UGV stays at full)"
    )
    exposure: ExposureConfig = ExposureConfig()
    noise: SensorNoiseConfig = SensorNoiseConfig()
    blur: MotionBlurConfig = MotionBlurConfig()
    optics: OpticsConfig = OpticsConfig()
    ground: GroundConfig = GroundConfig()
    clutter: ClutterConfig = ClutterConfig()
    ugv: UGVAppearanceConfig = UGVAppearanceConfig()
    sky: SkyConfig = SkyConfig()

    def ideal(self) -> "RenderConfig":
        """A copy without sensor noise, exposure changes, motion blur or lens blur (geometry checks);
        ``SimConfig.noiseless()`` uses it, with zero latency."""
        return self.model_copy(
            update={
                "noise": self.noise.model_copy(update={"read_sigma_dn": 0.0, "shot_dn": 0.0}),
                "exposure": self.exposure.model_copy(update={"drift_sigma": 0.0, "step_rate_hz": 0.0}),
                "blur": self.blur.model_copy(update={"enabled": False}),
                "optics": self.optics.model_copy(update={"psf_sigma_px": 0.0}),
            }
        )


class SimConfig(StrictModel):
    """``configs/sim.yaml``."""

    rates: RatesConfig = RatesConfig()
    quadrotor: QuadrotorPlantConfig = QuadrotorPlantConfig()
    gimbal: GimbalServoConfig = GimbalServoConfig()
    measurement: MeasurementNoiseConfig = MeasurementNoiseConfig()
    ugv_motion: UGVMotionNoiseConfig = UGVMotionNoiseConfig()
    encoders: EncoderNoiseConfig = EncoderNoiseConfig()
    autopilot: AutopilotSensorConfig = AutopilotSensorConfig()
    limits: TrialLimitsConfig = TrialLimitsConfig()
    render: RenderConfig = RenderConfig()

    def noiseless(self) -> "SimConfig":
        """A copy with every noise sigma and latency set to zero (truth in, truth out)."""
        zero = lambda m: m.model_copy(update={k: 0.0 for k in type(m).model_fields})  # noqa: E731
        return self.model_copy(
            update={
                "measurement": zero(self.measurement),
                "ugv_motion": self.ugv_motion.model_copy(
                    update={"v_x_sigma_m_s": 0.0, "a_x_sigma_m_s2": 0.0, "omega_z_sigma_rad_s": 0.0, "latency_s": 0.0,
                            "source": "truth"}
                ),
                "encoders": zero(self.encoders),
                "autopilot": zero(self.autopilot),
                "render": self.render.ideal().model_copy(update={"latency_s": 0.0, "latency_jitter_s": 0.0}),
            }
        )


def load_sim_config(path: str | Path = "sim.yaml", ugv_motion_source: str | None = None) -> SimConfig:
    """Load and validate ``configs/sim.yaml`` (or another file); errors name the field.
    ``ugv_motion_source`` ('truth' | 'odometry') overrides ``ugv_motion.source``."""
    cfg = load_config(path, SimConfig)
    if ugv_motion_source is None:
        return cfg
    return cfg.model_copy(update={"ugv_motion": UGVMotionNoiseConfig.model_validate(
        {**cfg.ugv_motion.model_dump(), "source": ugv_motion_source})})
