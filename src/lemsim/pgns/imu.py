"""The Inertial Measurement Unit of the seed's sheet L (L-10 … L-31) with its PSA and CDUs.

Frames and matrices (``r_to = M_to_from r_from``):

* ``g = body_from_m`` (D-40), ``c = desired_from_m`` (the desired platform R, REFSMMAT; D-20/D-30);
* ``P = platform_from_m``: the actual stable member P. It is the IMU's primary state, so that a
  change of the desired reference c moves neither the platform nor the gimbals (§II.A.1.d);
* ``Q = platform_from_desired = P cᵀ`` (L-11: "transformation from reference frame to actual LEM
  platform frame");
* ``d' = body_from_platform = g cᵀ Qᵀ = g Pᵀ`` (L-17); with no drift d' = d = g cᵀ.

Euler sequence (one for all of sheet L, and the one of Q-35): a rotation θ about Y, then ψ about
the new Z, then φ about the new X,

    E(θ, ψ, φ) = rot_x(φ) rot_z(ψ) rot_y(θ),       first row (cψ cθ, sψ, −cψ sθ)        (L-11)

* the gimbal angles are that sequence from the platform to the body: θ_IMU inner, ψ_IMU middle,
  φ_IMU outer, d' = E(θ_IMU, ψ_IMU, φ_IMU), read back by (L-10)
  θ = atan2(−d'₁₃, d'₁₁), ψ = atan2(d'₁₂, √(d'₁₁² + d'₁₃²)), φ = atan2(−d'₃₂, d'₂₂);
* the drift Euler angles (θ_d, ψ_d, φ_d) relate the platform to its reference (L-12):
  P = E(θ_d, ψ_d, φ_d) P_ref. The seed writes Q = E(θ_d, ψ_d, φ_d) with θ_d0… re-initialised with
  Q (L-14a); we keep the angles zero at each re-initialisation and put the orientation into the
  reference P_ref (the same Q, no Euler singularity for an arbitrary uncage attitude);
* Euler rates from platform rates ω (platform axes):                                     (L-13)
  θ̇ = (ω_y cos φ − ω_z sin φ)/cos ψ,  ψ̇ = ω_z cos φ + ω_y sin φ,  φ̇ = ω_x − tan ψ (ω_y cos φ − ω_z sin φ)
  or, simplified (l-1), θ̇ = ω_y, ψ̇ = ω_z, φ̇ = ω_x (``l1_simplified = 1``).

The full form is integrated exactly for a platform rate held constant over the frame,
P ← R(ω dt) P with R the frame rotation about ω by |ω| dt (the flow of L-13; a test checks it
against a fine RK4 integration of L-13 itself); the l-1 form steps the angles and rebuilds P.

Platform rate (platform axes), each term gated as on sheet L (L-12, L-13):

    ω = B320 ω_drift  +  B335 ω_coarse  +  B399 ω_fine  +  M(θ_d, ψ_d, φ_d) e_disturb

* ω_drift: the gyro drift model (L-26, ``gyro.py``), B320 = 3.2 kc IRIG reference ("drift loops");
* ω_coarse, ω_fine: the align slews (L-30, L-31): the error angles (θ, ψ, φ)_e (Q-35: the
  desired frame is reached from the platform by θ about the platform Y, ψ about the new Z, φ about
  the new X) are slewed one axis after the other at constant rates about the platform's current
  Y, then Z, then X axis until each is within its tolerance. This null is exact at any size
  (adding the error angles to the drift Euler angles, as the OCR reads, is exact only to first
  order; for a start from zero drift angles the two are the same). The coarse slew needs the
  800 cps coarse-align amplifiers (B321), the fine slew the gyro torquing reference (B320);
* e_disturb (Euler rates): the disturbing functions of L-13, θ1(t)… while the gyro spin supply is
  lost (1 − B325 B326), θ2(t)… while the 3.2 kc reference is lost (1 − B320), θ3(t)… while the
  3.2 kc or 800 cps (or, reconstructed, the −28 VDC B322) to the servo or coarse-align amplifiers
  is lost (1 − B320 B321 B322), and the seed-literal CDU terms B51–B53 (``cdu.py``); M maps Euler
  rates to platform rates (inverse of L-13). The seed asks for "arbitrary time dependent elements
  θ(t), ψ(t), φ(t)" (§II.A.1.c): each of the three functions is its rate vector times a shape
  s(t) (:func:`disturbance_shape_factor`, L-13d): 0 constant (the default: s = 1), 1 step
  (s = 1 from ``disturbance_start_s``), 2 ramp (s = (t − t₀)/T from t₀), 3 sinusoid
  (s = sin 2π(t − t₀)/T from t₀), evaluated at the middle of the frame (so a ramp's angle is
  integrated exactly).

Modes:

* cage (crew switch, or the turn-on cage after power comes on): d' = I, all gimbal angles read 0,
  the platform follows the body (P = g), drift loops and the FIM are off (§II.A.1.b). At uncage Q is
  re-initialised, Q = g cᵀ (L-14), and the drift angles with it (L-14a);
* power off (B323 = 0): drift integration stops (B320 = 0) and the disturbing functions, if set,
  drive the platform (§II.A.1.c); at power on the IMU exits into cage for ``power_on_cage_s``;
* a new desired reference c changes Q = P cᵀ and the misalignment but not the gimbals; the platform
  follows it only through a realignment (§II.A.1.d).

An alignment start (rising edge of B335 or B399) latches the commanded error angles and makes
the present platform the drift reference (drift angles from there).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from lemsim.frames import quat_to_dcm, rot_x, rot_y, rot_z
from lemsim.pgns.accelerometer import (
    AccelParams,
    PipaState,
    accel_output_mps2,
    pipa_fail_b18,
    pipa_step,
    resolve_to_platform,
    sensed_accel_body,
)
from lemsim.pgns.cdu import (
    CduParams,
    angle_to_counts,
    cdu_euler_rate_disturbance,
    cdu_fail_vector,
    cdu_step,
    counts_to_angle,
)
from lemsim.pgns.gyro import GyroParams, gyro_drift_rates_radps
from lemsim.pgns.psa import PsaParams, failure_indicating_module, psa_power, servo_errors_vrms
from lemsim.pgns.temperature import TemperatureParams, temperature_step, temperatures
from lemsim.pytree import pytree_dataclass, replace, replace_path
from lemsim.units import ARCSEC, DEG, MERU

Array = jnp.ndarray


def _f(x) -> Array:
    return jnp.asarray(x, dtype=jnp.float64)


# --- parameters, state, drive, commands ---------------------------------------------------------

@pytree_dataclass
class ImuParams:
    """Every switch, coefficient and tolerance of the IMU, PSA and CDUs (array leaves).

    Triplets of Euler quantities are ordered (θ, ψ, φ) = (about platform Y, new Z, new X), which is
    also (inner, middle, outer) for gimbal quantities. ``ImuParams.default()``: every error zero,
    every supply present, the seed's tolerances.
    """

    gyro: GyroParams
    accel: AccelParams
    temperature: TemperatureParams
    psa: PsaParams
    cdu: CduParams
    l1_simplified: Array
    """0 = the full Euler-rate resolution (L-13), 1 = the simplified form (l-1)."""
    spin_supply_loss_rates_radps: Array
    """(θ1, ψ1, φ1)(t) of L-13 as constant Euler rates (rad/s): platform motion while the gyro spin
    supply is lost (1 − B325 B326)."""
    reference_loss_rates_radps: Array
    """(θ2, ψ2, φ2)(t) of L-13 (rad/s): while the 3.2 kc reference is lost (1 − B320)."""
    amplifier_loss_rates_radps: Array
    """(θ3, ψ3, φ3)(t) of L-13 (rad/s): while 3.2 kc or 800 cps to the servo or coarse-align
    amplifiers is lost, or their −28 VDC (1 − B320 B321 B322, docs/imu_reconstruction.md)."""
    coarse_slew_rate_radps: Array
    """(θ̇, ψ̇, φ̇)_ec: constant coarse-align slew rates (L-30), rad/s. Assumed 2 °/s."""
    fine_slew_rate_radps: Array
    """(θ̇, ψ̇, φ̇)_ef: constant fine-align slew rates (L-31), rad/s. Assumed 0.1 °/s."""
    coarse_tolerance_rad: Array
    """(Δθ, Δψ, Δφ)_ec: coarse-align error tolerance (L-30), symbol table 1° (rad)."""
    fine_tolerance_rad: Array
    """(Δθ, Δψ, Δφ)_ef: fine-align error tolerance (L-31), symbol table 100 arcsec (rad)."""
    gimbal_lock_warning_rad: Array
    """ψ_GL: |middle gimbal| at which the gimbal-lock warning is given: 70° (rad)."""
    power_on_cage_s: Array
    """Cage held after IMU power comes on before the automatic uncage (s). The seed: "at power turn
    on the IMU should exit into the cage mode"; duration assumed 90 s (Apollo turn-on delay)."""
    disturbance_shape: Array
    """(3,) shape code of the (spin-supply, reference, amplifier) disturbing functions of L-13:
    0 constant (default), 1 step, 2 ramp, 3 sinusoid (L-13d)."""
    disturbance_start_s: Array
    """(3,) t₀ of the step, ramp and sinusoid shapes (s of simulated time)."""
    disturbance_period_s: Array
    """(3,) T: the ramp reaches the given rate T after t₀; the sinusoid's period (s)."""
    cage_insert: Array
    """Instructor's B336 insertion: 1 cages the IMU whatever the crew's CAGE switch (0 = normal)."""
    coarse_align_available: Array
    """1 = B335 (coarse align enable) reaches the IMU; 0 = failed: no coarse-align slew."""
    fine_align_available: Array
    """1 = B399 (fine align enable) reaches the IMU; 0 = failed: no fine-align (gyro torquing) slew."""

    @classmethod
    def default(cls) -> "ImuParams":
        z3 = _f([0.0, 0.0, 0.0])
        return cls(
            gyro=GyroParams.default(),
            accel=AccelParams.default(),
            temperature=TemperatureParams.default(),
            psa=PsaParams.default(),
            cdu=CduParams.default(),
            l1_simplified=_f(0.0),
            spin_supply_loss_rates_radps=z3,
            reference_loss_rates_radps=z3,
            amplifier_loss_rates_radps=z3,
            coarse_slew_rate_radps=_f([2.0 * DEG] * 3),
            fine_slew_rate_radps=_f([0.1 * DEG] * 3),
            coarse_tolerance_rad=_f([1.0 * DEG] * 3),
            fine_tolerance_rad=_f([100.0 * ARCSEC] * 3),
            gimbal_lock_warning_rad=_f(70.0 * DEG),
            power_on_cage_s=_f(90.0),
            disturbance_shape=z3,
            disturbance_start_s=z3,
            disturbance_period_s=_f([1.0, 1.0, 1.0]),
            cage_insert=_f(0.0),
            coarse_align_available=_f(1.0),
            fine_align_available=_f(1.0),
        )


@pytree_dataclass
class ImuDrive:
    """The true motion handed to the IMU each frame by the executive (at the end of the frame)."""

    body_from_m: Array
    """g_ij (D-40), 3×3."""
    desired_from_m: Array
    """c_ij: the desired platform (REFSMMAT), 3×3."""
    omega_body_radps: Array
    """p, q, r (C-11), body axes."""
    omega_dot_body_radps2: Array
    """ṗ, q̇, ṙ, body axes."""
    specific_force_body_mps2: Array
    """F_B/m_L at the CG, non-gravitational, body axes."""
    time_s: Array
    cg_position_body_m: Array | None = None
    """Optional: instantaneous CG (same origin as ``AccelParams.imu_position_body_m``); when None
    ``AccelParams.cg_position_body_m`` is used."""


@pytree_dataclass
class ImuCommands:
    """Crew and LGC commands of one frame (0/1 switches as float arrays)."""

    cage_switch: Array
    """IMU CAGE switch (1 = cage)."""
    operate_power: Array
    """IMU OPERATE power switch (B584 source; 1 = on)."""
    standby_power: Array
    """IMU STANDBY power switch (B581 source; 1 = on)."""
    coarse_align_enable: Array
    """B335 coarse align enable (rising edge starts a coarse alignment)."""
    coarse_align_errors_rad: Array
    """(θ, ψ, φ)_ec: coarse-align error angles (Q-35), rad."""
    fine_align_enable: Array
    """B399 fine align enable (rising edge starts a fine alignment)."""
    fine_align_errors_rad: Array
    """(θ, ψ, φ)_ef: fine-align error angles (Q-35), rad."""
    reset_velocity: Array
    """1 = re-initialise V/acc (L-21) this frame."""

    @classmethod
    def default(cls) -> "ImuCommands":
        z3 = _f([0.0, 0.0, 0.0])
        return cls(cage_switch=_f(0.0), operate_power=_f(1.0), standby_power=_f(1.0),
                   coarse_align_enable=_f(0.0), coarse_align_errors_rad=z3,
                   fine_align_enable=_f(0.0), fine_align_errors_rad=z3, reset_velocity=_f(0.0))


@pytree_dataclass
class AlignState:
    """One align loop (L-30 or L-31)."""

    target_rad: Array
    """Latched error angles (θ, ψ, φ)_e."""
    progress_rad: Array
    """∫ (θ̇, ψ̇, φ̇)_e dt slewed so far."""
    enable_prev: Array
    """The enable (B335 or B399) of the previous frame (edge detection)."""

    @classmethod
    def idle(cls) -> "AlignState":
        return cls(jnp.zeros(3), jnp.zeros(3), _f(0.0))


@pytree_dataclass
class ImuState:
    platform_from_m: Array
    """P: the actual stable member relative to M (3×3)."""
    reference_from_m: Array
    """P_ref: the platform at the last re-initialisation / alignment start (drift angles from it)."""
    drift_angles_rad: Array
    """(θ_d, ψ_d, φ_d) (L-12): P = E(θ_d, ψ_d, φ_d) P_ref."""
    platform_from_desired: Array
    """Q_ij (L-11), actual platform from desired."""
    body_from_platform: Array
    """d'_ij (L-17)."""
    gimbal_angles_rad: Array
    """Analog gimbal angles (θ, ψ, φ)_IMU (inner, middle, outer), (L-10)."""
    platform_rate_radps: Array
    """Inertial rate of the platform (platform axes) over the last frame."""
    cdu_counts: Array
    """CDU read counters (inner, middle, outer), integer-valued, 2π/2¹⁶ per count."""
    cdu_disturbance_rad: Array
    """Integrated rate part of the CDU disturbing functions."""
    pipa: PipaState
    delta_temp_degf: Array
    """ΔT_A (L-21b)."""
    caged: Array
    operate_prev: Array
    """B323 of the previous frame (power-on edge)."""
    cage_timer_s: Array
    """Time left in the turn-on cage."""
    coarse: AlignState
    fine: AlignState
    time_s: Array
    key: Array
    """PRNG key data (uint32[2]) for the noise terms."""


# --- rotations of sheet L ----------------------------------------------------------------------

def euler_dcm(angles: Array) -> Array:
    """E(θ, ψ, φ) = rot_x(φ) rot_z(ψ) rot_y(θ): the Euler matrix of Q (L-11) and of d' (L-10)."""
    th, ps, ph = angles[..., 0], angles[..., 1], angles[..., 2]
    return rot_x(ph) @ rot_z(ps) @ rot_y(th)


def euler_angles(m: Array) -> Array:
    """(θ, ψ, φ) of a matrix E(θ, ψ, φ) (L-10 for d', Q-35 for S**); ψ in [−π/2, π/2]."""
    th = jnp.arctan2(-m[..., 0, 2], m[..., 0, 0])
    ps = jnp.arctan2(m[..., 0, 1], jnp.sqrt(m[..., 0, 0] ** 2 + m[..., 0, 2] ** 2))
    ph = jnp.arctan2(-m[..., 2, 1], m[..., 1, 1])
    return jnp.stack([th, ps, ph], -1)


def gimbal_angles_from_dcm(body_from_platform: Array) -> Array:
    """Indicated gimbal angles (inner θ, middle ψ, outer φ)_IMU from d' (L-10)."""
    return euler_angles(body_from_platform)


def body_from_platform(body_from_m: Array, desired_from_m: Array, platform_from_desired: Array) -> Array:
    """d' = g cᵀ Qᵀ (L-17)."""
    return body_from_m @ jnp.swapaxes(desired_from_m, -1, -2) @ jnp.swapaxes(platform_from_desired, -1, -2)


def body_from_m_from_gimbals(gimbal_angles_rad: Array, platform_from_desired: Array, desired_from_m: Array) -> Array:
    """The inverse of L-10/L-17: g = E(θ, ψ, φ)_IMU Q c (what the LGC does with its CDU angles)."""
    return euler_dcm(gimbal_angles_rad) @ platform_from_desired @ desired_from_m


def uncage_platform_from_desired(body_from_m: Array, desired_from_m: Array) -> Array:
    """Q at uncage, d' = I: Q = g cᵀ (L-14)."""
    return body_from_m @ jnp.swapaxes(desired_from_m, -1, -2)


def _safe_cos(x):
    c = jnp.cos(x)
    return jnp.where(jnp.abs(c) < 1e-12, jnp.where(c < 0, -1e-12, 1e-12), c)


def euler_rates_l13(angles: Array, omega: Array) -> Array:
    """(θ̇, ψ̇, φ̇) from the rate ω of the rotated frame in its own axes (L-13)."""
    ps, ph = angles[..., 1], angles[..., 2]
    wx, wy, wz = omega[..., 0], omega[..., 1], omega[..., 2]
    a = wy * jnp.cos(ph) - wz * jnp.sin(ph)
    cps = _safe_cos(ps)
    th_dot = a / cps
    ps_dot = wz * jnp.cos(ph) + wy * jnp.sin(ph)
    ph_dot = wx - jnp.sin(ps) / cps * a
    return jnp.stack([th_dot, ps_dot, ph_dot], -1)


def euler_rates_l1(omega: Array) -> Array:
    """The simplified Euler rates (l-1): θ̇ = ω_y, ψ̇ = ω_z, φ̇ = ω_x."""
    return jnp.stack([omega[..., 1], omega[..., 2], omega[..., 0]], -1)


def rates_from_euler_rates(angles: Array, euler_rates: Array) -> Array:
    """ω (rotated-frame axes) from (θ̇, ψ̇, φ̇): the inverse of (L-13)."""
    ps, ph = angles[..., 1], angles[..., 2]
    td, pd, fd = euler_rates[..., 0], euler_rates[..., 1], euler_rates[..., 2]
    cps, sps, cph, sph = jnp.cos(ps), jnp.sin(ps), jnp.cos(ph), jnp.sin(ph)
    return jnp.stack([sps * td + fd, cph * cps * td + sph * pd, -sph * cps * td + cph * pd], -1)


def frame_rotation(rotation_vector: Array) -> Array:
    """Frame rotation by |v| about v (components in the turned frame): exp(−[v×])."""
    n2 = jnp.sum(rotation_vector * rotation_vector, -1)
    small = n2 < 1e-20
    n = jnp.sqrt(jnp.where(small, 1.0, n2))
    s = jnp.where(small, 0.5 - n2 / 48.0, jnp.sin(0.5 * n) / n)
    w = jnp.where(small, 1.0 - n2 / 8.0, jnp.cos(0.5 * n))
    q = jnp.concatenate([w[..., None], s[..., None] * rotation_vector], -1)
    return quat_to_dcm(q)


def rotation_vector(m: Array) -> Array:
    """The rotation vector v with m = frame_rotation(v) (|v| < π): the misalignment of Q."""
    s = 0.5 * jnp.stack([m[..., 1, 2] - m[..., 2, 1], m[..., 2, 0] - m[..., 0, 2], m[..., 0, 1] - m[..., 1, 0]], -1)
    c = 0.5 * (m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2] - 1.0)
    sn2 = jnp.sum(s * s, -1)
    tiny = sn2 < 1e-30
    sn = jnp.sqrt(jnp.where(tiny, 1.0, sn2))
    ang = jnp.arctan2(sn, c)
    scale = jnp.where(tiny, 1.0, ang / sn)
    return s * scale[..., None]


def _xyz_from_euler_order(e: Array) -> Array:
    """(θ, ψ, φ)-ordered platform-axis quantities (Y, Z, X) → (x, y, z)."""
    return jnp.stack([e[..., 2], e[..., 0], e[..., 1]], -1)


def _or(*bs):
    out = 1.0
    for b in bs:
        out = out * (1.0 - b)
    return 1.0 - out


def disturbance_shape_factor(shape: Array, start_s: Array, period_s: Array, time_s: Array) -> Array:
    """s(t) of the L-13 disturbing functions (L-13d), one per function: 0 constant 1, 1 step
    1(t ≥ t₀), 2 ramp (t − t₀)/T for t ≥ t₀, 3 sinusoid sin(2π (t − t₀)/T) for t ≥ t₀ (0 before)."""
    tau = time_s - start_s
    after = (tau >= 0.0).astype(jnp.float64)
    period = jnp.where(jnp.abs(period_s) > 0.0, period_s, 1.0)
    ramp = jnp.maximum(tau, 0.0) / period
    sine = jnp.sin(2.0 * jnp.pi * tau / period) * after
    return jnp.where(shape < 0.5, 1.0, jnp.where(shape < 1.5, after, jnp.where(shape < 2.5, ramp, sine)))


# --- align slews (L-30, L-31) --------------------------------------------------------------------

def align_slew(target: Array, progress: Array, rate: Array, tolerance: Array, dt: Array, active: Array):
    """One frame of a sequential align slew (L-30, L-31).

    Axis k (θ, then ψ, then φ) moves only when the axes before it are within tolerance; it moves
    at its constant rate toward its error angle, never past it, until |∫ rate dt − angle| ≤ tolerance.
    Returns ``(progress, applied_rates, busy)``, rates in (θ̇, ψ̇, φ̇) order.
    """
    rem = target - progress
    done = (jnp.abs(rem) <= tolerance).astype(jnp.float64)
    before_done = jnp.stack([_f(1.0), done[0], done[0] * done[1]])
    moving = active * before_done * (1.0 - done)
    dt_safe = jnp.maximum(dt, 1e-12)
    speed = jnp.minimum(rate, jnp.abs(rem) / dt_safe)
    applied = jnp.sign(rem) * speed * moving
    busy = active * (1.0 - done[0] * done[1] * done[2])
    return progress + applied * dt, applied, busy


# --- the frame ---------------------------------------------------------------------------------

def _cg(p: ImuParams, drive: ImuDrive) -> Array:
    return p.accel.cg_position_body_m if drive.cg_position_body_m is None else drive.cg_position_body_m


def _noise(key_data: Array, p: ImuParams):
    """(new key, gyro normals, accelerometer normals); the PRNG runs only when a noise term is set."""
    on = jnp.any(p.gyro.angle_random_walk_rad_per_rts != 0.0) | jnp.any(p.accel.velocity_random_walk_mps_per_rts != 0.0)

    def draw(k):
        k, a, b = jax.random.split(jax.random.wrap_key_data(k), 3)
        return jax.random.key_data(k), jax.random.normal(a, (3,)), jax.random.normal(b, (3,))

    def quiet(k):
        return k, jnp.zeros(3), jnp.zeros(3)

    return jax.lax.cond(on, draw, quiet, key_data)


def imu_initial_state(params: ImuParams, drive: ImuDrive, key: Array | None = None) -> ImuState:
    """IMU operating, uncaged, platform aligned to the desired frame (Q = I), counters zero."""
    g = jnp.asarray(drive.body_from_m, jnp.float64)
    c = jnp.asarray(drive.desired_from_m, jnp.float64)
    dprime = g @ c.T
    gimbals = gimbal_angles_from_dcm(dprime)
    a_b = sensed_accel_body(params.accel, drive.specific_force_body_mps2, drive.omega_body_radps,
                            drive.omega_dot_body_radps2, _cg(params, drive))
    a_imu = resolve_to_platform(dprime, a_b)
    a_out = accel_output_mps2(params.accel, a_imu, _f(0.0), _f(1.0))
    if key is None:
        key = jax.random.key(0)
    if jnp.issubdtype(jnp.asarray(key).dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    return ImuState(
        platform_from_m=c, reference_from_m=c, drift_angles_rad=jnp.zeros(3), platform_from_desired=jnp.eye(3),
        body_from_platform=dprime, gimbal_angles_rad=gimbals, platform_rate_radps=jnp.zeros(3),
        cdu_counts=angle_to_counts(gimbals), cdu_disturbance_rad=jnp.zeros(3),
        pipa=PipaState.zero(a_out), delta_temp_degf=_f(0.0), caged=_f(0.0), operate_prev=_f(1.0),
        cage_timer_s=_f(0.0), coarse=AlignState.idle(), fine=AlignState.idle(),
        time_s=jnp.asarray(drive.time_s, jnp.float64), key=jnp.asarray(key),
    )


def imu_update(params: ImuParams, state: ImuState, drive: ImuDrive, cmd: ImuCommands, dt,
               state_channels: bool = True):
    """Advance the IMU, PSA and CDUs by one frame of ``dt`` seconds; ``drive`` is the true motion at
    the end of the frame. Returns ``(state, telemetry)`` (channels: ``IMU_CHANNELS``; with
    ``state_channels`` false, not those of :func:`imu_state_channels`, which the simulator's frame
    forms from the state when it makes a record instead of carrying them)."""
    p, s = params, state
    dt = jnp.asarray(dt, jnp.float64)
    g = jnp.asarray(drive.body_from_m, jnp.float64)
    c = jnp.asarray(drive.desired_from_m, jnp.float64)
    w_body = drive.omega_body_radps
    eye = jnp.eye(3)

    # PSA power (symbol table) and temperature (L-21b)
    pw = psa_power(p.psa, cmd.operate_power, cmd.standby_power)
    d_temp = temperature_step(p.temperature, s.delta_temp_degf, pw.b321, dt, pw.b324)

    # modes: turn-on cage, crew cage, uncage re-initialisation (L-14, L-14a)
    on_edge = pw.b323 * (1.0 - s.operate_prev)
    timer = jnp.where(on_edge > 0.5, p.power_on_cage_s, jnp.maximum(s.cage_timer_s - dt, 0.0))
    caged = pw.b323 * _or(cmd.cage_switch, p.cage_insert, (timer > 1e-6).astype(jnp.float64))   # (float-safe end)
    uncage_edge = s.caged * (1.0 - caged)
    reinit = _or(caged, uncage_edge, on_edge)

    # align loops (L-30, L-31): latch on the rising edge, re-base the drift reference
    c_start = cmd.coarse_align_enable * (1.0 - s.coarse.enable_prev)
    f_start = cmd.fine_align_enable * (1.0 - s.fine.enable_prev)
    start = _or(c_start, f_start)
    p_prev = s.platform_from_m
    p_ref = jnp.where(start > 0.5, p_prev, s.reference_from_m)
    angles = jnp.where(start > 0.5, 0.0, s.drift_angles_rad)
    c_target = jnp.where(c_start > 0.5, cmd.coarse_align_errors_rad, s.coarse.target_rad)
    c_prog = jnp.where(c_start > 0.5, 0.0, s.coarse.progress_rad)
    f_target = jnp.where(f_start > 0.5, cmd.fine_align_errors_rad, s.fine.target_rad)
    f_prog = jnp.where(f_start > 0.5, 0.0, s.fine.progress_rad)
    c_active = cmd.coarse_align_enable * p.coarse_align_available * pw.b321 * pw.b322 * (1.0 - reinit)
    c_prog, c_rates, c_busy = align_slew(c_target, c_prog, p.coarse_slew_rate_radps, p.coarse_tolerance_rad, dt, c_active)
    # fine align torques the gyros (3.2 kc, B320) and the gimbal servo amplifiers follow (−28 VDC, B322)
    f_active = cmd.fine_align_enable * p.fine_align_available * pw.b320 * pw.b322 * (1.0 - reinit) * (1.0 - c_busy)
    f_prog, f_rates, f_busy = align_slew(f_target, f_prog, p.fine_slew_rate_radps, p.fine_tolerance_rad, dt, f_active)
    align_xyz = _xyz_from_euler_order(c_rates + f_rates)

    # sensed acceleration (L-24, L-2/L-3) and gyro drift (L-26) with the platform of the frame start
    a_b = sensed_accel_body(p.accel, drive.specific_force_body_mps2, w_body, drive.omega_dot_body_radps2, _cg(p, drive))
    a_imu_start = resolve_to_platform(g @ p_prev.T, a_b)
    w_drift = gyro_drift_rates_radps(p.gyro, a_imu_start, d_temp)
    dt_safe = jnp.maximum(dt, 1e-12)
    key, n_gyro, n_acc = _noise(s.key, p)
    w_noise = p.gyro.angle_random_walk_rad_per_rts * n_gyro / jnp.sqrt(dt_safe)
    w_phys = pw.b320 * (w_drift + w_noise) + align_xyz

    # disturbing functions of L-13 (Euler rates)
    spin_lost = 1.0 - pw.b325 * pw.b326
    ref_lost = 1.0 - pw.b320
    amp_lost = 1.0 - pw.b320 * pw.b321 * pw.b322
    shape = disturbance_shape_factor(p.disturbance_shape, p.disturbance_start_s, p.disturbance_period_s,
                                     s.time_s + 0.5 * dt)                                    # L-13d
    e_dist = (spin_lost * shape[0] * p.spin_supply_loss_rates_radps
              + ref_lost * shape[1] * p.reference_loss_rates_radps
              + amp_lost * shape[2] * p.amplifier_loss_rates_radps + cdu_euler_rate_disturbance(p.cdu))

    # platform: full L-13 (exact flow) or simplified l-1 (L-11, L-12, L-13); a cond, so an
    # unbatched run pays for one form only
    def full_form(args):
        angles, w_phys, e_dist, p_prev, p_ref = args
        w_full = w_phys + rates_from_euler_rates(angles, e_dist)
        plat = frame_rotation(w_full * dt) @ p_prev
        return plat, euler_angles(plat @ p_ref.T), w_full

    def l1_form(args):
        angles, w_phys, e_dist, p_prev, p_ref = args
        e_rates = euler_rates_l1(w_phys) + e_dist
        ang = angles + e_rates * dt
        return euler_dcm(ang) @ p_ref, ang, rates_from_euler_rates(ang, e_rates)

    plat, angles, w_plat = jax.lax.cond(p.l1_simplified > 0.5, l1_form, full_form,
                                        (angles, w_phys, e_dist, p_prev, p_ref))
    # cage / re-initialisation: platform locked to the body (L-14, L-14a)
    rein = reinit > 0.5
    plat = jnp.where(rein, g, plat)
    p_ref = jnp.where(rein, g, p_ref)
    angles = jnp.where(rein, 0.0, angles)
    q = plat @ c.T                                   # L-11
    dprime = jnp.where(rein, eye, g @ plat.T)         # L-17
    w_plat = jnp.where(rein, dprime.T @ w_body, w_plat)

    # gimbal angles (L-10), CDU counters, servo errors and FIM (L-10a)
    gimbals = gimbal_angles_from_dcm(dprime)
    counts, cdu_dist, b60 = cdu_step(p.cdu, s.cdu_counts, s.cdu_disturbance_rad, gimbals, dt)
    gimbal_rates = euler_rates_l13(gimbals, w_body - dprime @ w_plat) * (1.0 - reinit)
    e_servo = servo_errors_vrms(p.psa, gimbal_rates)
    b327, b328, b329, b330 = failure_indicating_module(p.psa, e_servo, pw, caged)

    # accelerometers and PIPAs (L-23, L-22, L-20, L-21)
    a_imu = resolve_to_platform(dprime, a_b)
    a_out = accel_output_mps2(p.accel, a_imu, d_temp, pw.b320)
    noise_dv = (p.accel.velocity_random_walk_mps_per_rts * jnp.sqrt(dt_safe) * n_acc
                * p.accel.output_on() * pw.b320)
    pipa = pipa_step(p.accel, s.pipa, a_out, noise_dv, dt, cmd.reset_velocity)
    b18 = pipa_fail_b18(p.accel, pipa)

    b5 = temperatures(p.temperature, d_temp)[2]    # (TA, TG: imu_state_channels)

    new = ImuState(
        platform_from_m=plat, reference_from_m=p_ref, drift_angles_rad=angles, platform_from_desired=q,
        body_from_platform=dprime, gimbal_angles_rad=gimbals, platform_rate_radps=w_plat,
        cdu_counts=counts, cdu_disturbance_rad=cdu_dist, pipa=pipa, delta_temp_degf=d_temp, caged=caged,
        operate_prev=pw.b323, cage_timer_s=timer,
        coarse=AlignState(c_target, c_prog, jnp.asarray(cmd.coarse_align_enable, jnp.float64)),
        fine=AlignState(f_target, f_prog, jnp.asarray(cmd.fine_align_enable, jnp.float64)),
        time_s=jnp.asarray(drive.time_s, jnp.float64), key=key,
    )

    lock = (jnp.abs(gimbals[1]) >= p.gimbal_lock_warning_rad).astype(jnp.float64)
    # the channels of the frame's motion and the discretes the LGC reads (imu_state_channels: the rest)
    tel = {
        "imu.gimbal_inner_rate_radps": gimbal_rates[0],
        "imu.gimbal_middle_rate_radps": gimbal_rates[1],
        "imu.gimbal_outer_rate_radps": gimbal_rates[2],
        "imu.gimbal_lock_warning": lock,
        "imu.gyro_drift_x_meru": w_drift[0] / MERU,
        "imu.gyro_drift_y_meru": w_drift[1] / MERU,
        "imu.gyro_drift_z_meru": w_drift[2] / MERU,
        "imu.b336_cage": caged,
        "imu.coarse_align_busy": c_busy,
        "imu.fine_align_busy": f_busy,
        "imu.b5_temp_out_of_limits": b5,
        "cdu.b60_iss_cdu_fail": b60,
        "pipa.accel_x_mps2": a_out[0],
        "pipa.accel_y_mps2": a_out[1],
        "pipa.accel_z_mps2": a_out[2],
        "pipa.b18_fail": b18,
        "psa.b320_3k2_reference": pw.b320,
        "psa.b321_800cps": pw.b321,
        "psa.b322_minus28vdc": pw.b322,
        "psa.b323_operate_28vdc": pw.b323,
        "psa.b324_standby_28vdc": pw.b324,
        "psa.b325_800cps_phase0": pw.b325,
        "psa.b326_800cps_phase90": pw.b326,
        "psa.servo_error_inner_vrms": e_servo[0],
        "psa.servo_error_middle_vrms": e_servo[1],
        "psa.servo_error_outer_vrms": e_servo[2],
        "psa.b327_outer_servo_error": b327,
        "psa.b328_inner_servo_error": b328,
        "psa.b329_middle_servo_error": b329,
        "psa.b330_fim": b330,
    }
    if state_channels:                          # static
        tel.update(imu_state_channels(p, new))
    tel = {k: jnp.asarray(v, jnp.float64) for k, v in tel.items()}
    return new, tel


def imu_state_channels(p: ImuParams, state: ImuState) -> dict:
    """The channels that are functions of the IMU's state and parameters alone: the gimbal and
    drift angles, the true misalignment (the rotation vector of Q), the align enables, the
    temperatures, the CDU counters and fail bits, the PIPA counts, velocities and limit flags.
    :func:`imu_update` returns them with the others; the simulator's frame carries only the
    others (``state_channels=False``) and forms these when it makes a record (the same values)."""
    gimbals, angles, pipa = state.gimbal_angles_rad, state.drift_angles_rad, state.pipa
    misalign = rotation_vector(state.platform_from_desired)
    ta, tg, _ = temperatures(p.temperature, state.delta_temp_degf)
    counts = state.cdu_counts
    fail = cdu_fail_vector(p.cdu)
    out = {
        "imu.gimbal_inner_rad": gimbals[0],
        "imu.gimbal_middle_rad": gimbals[1],
        "imu.gimbal_outer_rad": gimbals[2],
        "imu.drift_theta_rad": angles[0],
        "imu.drift_psi_rad": angles[1],
        "imu.drift_phi_rad": angles[2],
        "imu.b335_coarse_align_enable": state.coarse.enable_prev,
        "imu.b399_fine_align_enable": state.fine.enable_prev,
        "imu.ta_degf": ta,
        "imu.tg_degf": tg,
        "imu.delta_temperature_degf": state.delta_temp_degf,
        "cdu.b51_mg_fail": fail[1],
        "cdu.b52_ig_fail": fail[0],
        "cdu.b53_og_fail": fail[2],
    }
    for i, a in enumerate("xyz"):
        out[f"imu.misalignment_{a}_arcsec"] = misalign[i] / ARCSEC
        out[f"pipa.{a}_counts"] = pipa.counts[i]
        out[f"pipa.dv_{a}_mps"] = pipa.counts[i] * p.accel.pulse_mps
        out[f"pipa.v_{a}_mps"] = pipa.velocity_mps[i]
    for i, g in enumerate(("inner", "middle", "outer")):
        out[f"cdu.{g}_counts"] = counts[i]
        out[f"cdu.{g}_rad"] = counts_to_angle(counts[i])
    for i, (a, b) in enumerate((("x", 12), ("y", 13), ("z", 14))):
        out[f"pipa.b{b}_{a}_limit"] = pipa.limit_flags[i]
    return {k: jnp.asarray(v, jnp.float64) for k, v in out.items()}


# --- telemetry registry ------------------------------------------------------------------------

IMU_CHANNELS: list[tuple[str, str, str, str]] = [
    ("imu.gimbal_inner_rad", "rad", "P->B", "Analog inner gimbal angle θ_IMU (about platform Y), L-10."),
    ("imu.gimbal_middle_rad", "rad", "P->B", "Analog middle gimbal angle ψ_IMU, L-10."),
    ("imu.gimbal_outer_rad", "rad", "P->B", "Analog outer gimbal angle φ_IMU (about body X), L-10."),
    ("imu.gimbal_inner_rate_radps", "rad/s", "P->B", "Inner gimbal rate (drives the servo error e_y)."),
    ("imu.gimbal_middle_rate_radps", "rad/s", "P->B", "Middle gimbal rate (servo error e_m)."),
    ("imu.gimbal_outer_rate_radps", "rad/s", "P->B", "Outer gimbal rate (servo error e_o)."),
    ("imu.gimbal_lock_warning", "1", "-", "1 while |middle gimbal| >= psi_GL (70 deg)."),
    ("imu.misalignment_x_arcsec", "arcsec", "P from R",
     "True platform misalignment from the desired frame (rotation vector of Q), X."),
    ("imu.misalignment_y_arcsec", "arcsec", "P from R", "True platform misalignment, Y."),
    ("imu.misalignment_z_arcsec", "arcsec", "P from R", "True platform misalignment, Z."),
    ("imu.drift_theta_rad", "rad", "P from P_ref", "Drift Euler angle theta_d (about Y) since the last re-initialisation, L-12."),
    ("imu.drift_psi_rad", "rad", "P from P_ref", "Drift Euler angle psi_d (about new Z), L-12."),
    ("imu.drift_phi_rad", "rad", "P from P_ref", "Drift Euler angle phi_d (about new X), L-12."),
    ("imu.gyro_drift_x_meru", "meru", "P", "Gyro drift rate of the model (before the B320 gate), X gyro."),
    ("imu.gyro_drift_y_meru", "meru", "P", "Gyro drift rate, Y gyro."),
    ("imu.gyro_drift_z_meru", "meru", "P", "Gyro drift rate, Z gyro."),
    ("imu.b336_cage", "1", "-", "B336 IMU cage discrete."),
    ("imu.b335_coarse_align_enable", "1", "-", "B335 coarse align enable (as commanded)."),
    ("imu.b399_fine_align_enable", "1", "-", "B399 fine align enable (as commanded)."),
    ("imu.coarse_align_busy", "1", "-", "1 while the coarse-align slew (L-30) is in progress."),
    ("imu.fine_align_busy", "1", "-", "1 while the fine-align slew (L-31) is in progress."),
    ("imu.ta_degf", "degF", "-", "Accelerometer temperature TA, L-21b."),
    ("imu.tg_degf", "degF", "-", "Gyro temperature TG, L-21b."),
    ("imu.delta_temperature_degf", "degF", "-", "Temperature above nominal Delta T_A, L-21b."),
    ("imu.b5_temp_out_of_limits", "1", "-", "B5 IMU temperature out of limits, L-22a."),
    ("cdu.inner_counts", "count", "-", "Inner-gimbal CDU read counter (2 pi / 2^16 per count)."),
    ("cdu.middle_counts", "count", "-", "Middle-gimbal CDU read counter."),
    ("cdu.outer_counts", "count", "-", "Outer-gimbal CDU read counter."),
    ("cdu.inner_rad", "rad", "P->B", "Inner CDU angle (counts x LSB, in [0, 2 pi))."),
    ("cdu.middle_rad", "rad", "P->B", "Middle CDU angle."),
    ("cdu.outer_rad", "rad", "P->B", "Outer CDU angle."),
    ("cdu.b51_mg_fail", "1", "-", "B51 middle-gimbal CDU fail inserted."),
    ("cdu.b52_ig_fail", "1", "-", "B52 inner-gimbal CDU fail inserted."),
    ("cdu.b53_og_fail", "1", "-", "B53 outer-gimbal CDU fail inserted."),
    ("cdu.b60_iss_cdu_fail", "1", "-", "B60 CDU (ISS) fail discrete to the LGC."),
    ("pipa.accel_x_mps2", "m/s^2", "P", "Accelerometer output A_x/acc, L-20 (without noise)."),
    ("pipa.accel_y_mps2", "m/s^2", "P", "Accelerometer output A_y/acc, L-20."),
    ("pipa.accel_z_mps2", "m/s^2", "P", "Accelerometer output A_z/acc, L-20."),
    ("pipa.x_counts", "count", "P", "Cumulative X PIPA pulses (1 cm/s each); the LGC differences them."),
    ("pipa.y_counts", "count", "P", "Cumulative Y PIPA pulses."),
    ("pipa.z_counts", "count", "P", "Cumulative Z PIPA pulses."),
    ("pipa.dv_x_mps", "m/s", "P", "Accumulated quantised Delta V, X (counts x pulse)."),
    ("pipa.dv_y_mps", "m/s", "P", "Accumulated quantised Delta V, Y."),
    ("pipa.dv_z_mps", "m/s", "P", "Accumulated quantised Delta V, Z."),
    ("pipa.v_x_mps", "m/s", "P", "V_x/acc of L-21 (continuous, since the last re-initialisation)."),
    ("pipa.v_y_mps", "m/s", "P", "V_y/acc of L-21."),
    ("pipa.v_z_mps", "m/s", "P", "V_z/acc of L-21."),
    ("pipa.b12_x_limit", "1", "-", "B12 X velocity increment outside [K_x2, K_x1] in the last computer cycle."),
    ("pipa.b13_y_limit", "1", "-", "B13 Y velocity increment limit failure."),
    ("pipa.b14_z_limit", "1", "-", "B14 Z velocity increment limit failure."),
    ("pipa.b18_fail", "1", "-", "B18 PIPA fail (B12 or B13 or B14, or inserted)."),
    ("psa.b320_3k2_reference", "1", "-", "B320 28 V 3.2 kc IRIG/PIPA/servo reference present."),
    ("psa.b321_800cps", "1", "-", "B321 28 V 800 cps present."),
    ("psa.b322_minus28vdc", "1", "-", "B322 -28 VDC present."),
    ("psa.b323_operate_28vdc", "1", "-", "B323 +28 VDC operate present."),
    ("psa.b324_standby_28vdc", "1", "-", "B324 +28 VDC standby present."),
    ("psa.b325_800cps_phase0", "1", "-", "B325 800 cps, 0 deg phase of the two-phase (spin) supply."),
    ("psa.b326_800cps_phase90", "1", "-", "B326 800 cps, 90 deg phase of the two-phase (spin) supply."),
    ("psa.servo_error_inner_vrms", "V rms", "-", "Inner gimbal servo error e_y = K_y |inner rate|, L-10a."),
    ("psa.servo_error_middle_vrms", "V rms", "-", "Middle gimbal servo error e_m."),
    ("psa.servo_error_outer_vrms", "V rms", "-", "Outer gimbal servo error e_o."),
    ("psa.b327_outer_servo_error", "1", "-", "B327 e_o >= 5.5 V rms."),
    ("psa.b328_inner_servo_error", "1", "-", "B328 e_y >= 5.5 V rms."),
    ("psa.b329_middle_servo_error", "1", "-", "B329 e_m >= 5.5 V rms."),
    ("psa.b330_fim", "1", "-", "B330 IMU fail discrete from the Failure Indicating Module, L-10a."),
]


# --- parameter edits by name -----------------------------------------------------------------

def with_param(params, path: str, value):
    """Return ``params`` with the leaf at the dotted ``path`` replaced (``"accel.b406_x_increment_pass"``).

    The instructor station and scenario files set malfunctions this way; the shape must not
    change. (``lemsim.pytree.replace_path``.)
    """
    return replace_path(params, path, value)


__all__ = [
    "ImuParams", "ImuState", "ImuDrive", "ImuCommands", "AlignState", "IMU_CHANNELS", "imu_state_channels",
    "imu_initial_state", "imu_update", "with_param", "euler_dcm", "euler_angles",
    "gimbal_angles_from_dcm", "body_from_platform", "body_from_m_from_gimbals",
    "uncage_platform_from_desired", "euler_rates_l13", "euler_rates_l1", "rates_from_euler_rates",
    "frame_rotation", "rotation_vector", "align_slew", "disturbance_shape_factor",
]

