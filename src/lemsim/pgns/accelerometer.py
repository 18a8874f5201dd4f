"""Accelerometers and PIPAs of the IMU (sheet L-2; documentation §II.A.2.b–c).

Sensed acceleration at the IMU (the IMU is not at the CG):

    A_B = F_B/m_L + ΔA_B                                                   (L-24)
    ΔA_B = −ω × (ω × d̄) − ω̇ × d̄                                            (L-2)
    d̄ = ᾱ i_B + β̄ j_B + γ̄ k_B    (from the IMU to the instantaneous CG)      (L-25)

so with r = −d̄ (the IMU relative to the CG) ΔA_B = ω × (ω × r) + ω̇ × r, the acceleration of a
point of a rotating rigid body (gravity gradient across the lever arm neglected). The seed's
recommended simplification (small p, r, β̄ and angular accelerations) is

    A_x/B = F_x/m_L + ᾱ q²,   A_y/B = F_y/m_L − ᾱ p q,   A_z/B = F_z/m_L + γ̄ q²      (L-3)

(the OCR shows "−ᾱ q²" in the first line; expanding (L-2) gives +ᾱ q², the centripetal
acceleration of the IMU toward the CG; see docs/imu_reconstruction.md).

Resolution to the platform (accelerometers are on the stable member):

    A_IMU = d'ᵀ A_B                                                        (L-23)

Error model (L-22), reconstructed from the symbol table (the OCR'd box is garbled): for the x
accelerometer with cross axes (y, z) — cyclically (z, x) for y and (x, y) for z —

    ΔA_x = C_x + C_1x A_x + C_2x A_x² + C_3x A_y + C_4x A_x A_y + C_5x A_z + C_6x A_x A_z + C_xt ΔT_A

C bias, C_1 first-order and C_2 second-order scale factor, C_3, C_5 cross-coupling zero-bias
sensitivities, C_4, C_6 cross-coupling scale-factor sensitivities, C_t temperature coefficient.

Outputs (L-20) with the coast zeroing booleans B412–B414 (1 = output on):

    A_x/acc = B412 (A_x/IMU + ΔA_x/acc + noise)                             (L-20)

Velocity increments (L-21) over a computer cycle i, with B406–B408 (1 = increment passed, 0 =
failed) and the partial-degrade booleans B409–B411 (1 = the imputed error ΔV_xe is added):

    (ΔV_x/acc)_i = B406 [ ∫_{i−1}^{i} A_x/acc dt + B409 ΔV_xe ]
    (V_x/acc)_i  = (V_x/acc)_0 + Σ (ΔV_x/acc)                              (L-21)

The PIPAs deliver these increments as pulses of 1 cm/s ([LGC] REFERENCES) with the remainder
carried, so the cumulative count is always floor(V/1 cm/s): no pulse is lost. The LGC reads the
cumulative counters and differences them (every 2 s). B12–B14 are set when a computer-cycle
increment is ≥ K_1 (upper) or ≤ K_2 (lower limit); B18 (PIPA fail) = B12 ∨ B13 ∨ B14 (the
sheet's "T_B = B12 + B13 + B14 PIPA FAIL") or the instructor's insertion.

The PIPAs need the 3.2 kc PIPA reference (B320); without it they give no output.
"""

from __future__ import annotations

import jax.numpy as jnp

from lemsim.numerics import quantise_floor
from lemsim.pytree import pytree_dataclass

Array = jnp.ndarray

#: velocity per PIPA pulse (m/s), LM value [LGC].
PIPA_PULSE_MPS = 0.01


def _f(x) -> Array:
    return jnp.asarray(x, dtype=jnp.float64)


@pytree_dataclass
class AccelParams:
    """Accelerometer/PIPA errors, switches and geometry. Per-axis fields are (3,) arrays (x, y, z)."""

    bias_mps2: Array
    """C_x, C_y, C_z: bias (m/s²; seed ft/s²)."""
    scale_factor: Array
    """C_1x…: first-order scale-factor error (dimensionless)."""
    second_order_per_mps2: Array
    """C_2x…: second-order scale-factor error (1/(m/s²)), multiplies A_i²."""
    cross_bias_1: Array
    """C_3x…: cross-coupling zero-bias sensitivity to the first cross axis (y for x, z for y, x for z)."""
    cross_scale_1_per_mps2: Array
    """C_4x…: cross-coupling scale-factor sensitivity, multiplies A_i·A_(first cross axis)."""
    cross_bias_2: Array
    """C_5x…: cross-coupling zero-bias sensitivity to the second cross axis (z for x, x for y, y for z)."""
    cross_scale_2_per_mps2: Array
    """C_6x…: cross-coupling scale-factor sensitivity, multiplies A_i·A_(second cross axis)."""
    temperature_mps2_per_degf: Array
    """C_xt, C_yt, C_zt: offset per °F of temperature above nominal (m/s²/°F)."""
    velocity_random_walk_mps_per_rts: Array
    """The "Noise" of (L-20) as a velocity random walk (m/s/√s); 0 turns it off."""
    b406_x_increment_pass: Array
    """B406 (L-21): multiplies the x increment; 1 = normal, 0 = ΔV_x/acc failed."""
    b407_y_increment_pass: Array
    """B407 (L-21): 1 = normal, 0 = ΔV_y/acc failed."""
    b408_z_increment_pass: Array
    """B408 (L-21): 1 = normal, 0 = ΔV_z/acc failed."""
    b409_x_partial_degrade: Array
    """B409 (L-21): 1 = the imputed error ΔV_xe is added to each x increment (partial degrade)."""
    b410_y_partial_degrade: Array
    """B410 (L-21): 1 = ΔV_ye added."""
    b411_z_partial_degrade: Array
    """B411 (L-21): 1 = ΔV_ze added."""
    imputed_error_mps: Array
    """ΔV_xe, ΔV_ye, ΔV_ze: imputed velocity error per computer cycle for a partial degrade (m/s)."""
    b412_x_output_on: Array
    """B412 (L-20): multiplies the x output; 0 zeroes it during coast phases."""
    b413_y_output_on: Array
    """B413 (L-20): 0 zeroes the y output."""
    b414_z_output_on: Array
    """B414 (L-20): 0 zeroes the z output."""
    k_upper_mps: Array
    """K_x1, K_y1, K_z1: upper limit of a computer-cycle increment (m/s); B12–B14 at or above it.
    Default 64 m/s: 3,200 pulses/s of 1 cm/s over a 2 s cycle (assumed PIPA maximum)."""
    k_lower_mps: Array
    """K_x2, K_y2, K_z2: lower limit of a computer-cycle increment (m/s); B12–B14 at or below it."""
    b18_pipa_fail_insert: Array
    """Instructor insertion of B18 (PIPA fail) regardless of B12–B14 (1 = set)."""
    pulse_mps: Array
    """Velocity per PIPA pulse (m/s): 0.01."""
    computer_cycle_s: Array
    """Computer cycle over which (ΔV/acc)_i, ΔV_e and the K limits are taken (s): 2."""
    imu_position_body_m: Array
    """(α, β, γ)_IMU: IMU position from the body reference point (footpad-plane origin), body axes
    (m). Estimate: the navigation base in the upper ascent stage."""
    cg_position_body_m: Array
    """CG position used when the drive gives none (m, body axes, same origin)."""
    lever_arm_simplified: Array
    """0 = the full lever-arm acceleration (L-2), 1 = the seed's simplified form (L-3)."""

    @classmethod
    def default(cls) -> "AccelParams":
        z3 = _f([0.0, 0.0, 0.0])
        one = _f(1.0)
        return cls(
            bias_mps2=z3, scale_factor=z3, second_order_per_mps2=z3,
            cross_bias_1=z3, cross_scale_1_per_mps2=z3, cross_bias_2=z3, cross_scale_2_per_mps2=z3,
            temperature_mps2_per_degf=z3, velocity_random_walk_mps_per_rts=z3,
            b406_x_increment_pass=one, b407_y_increment_pass=one, b408_z_increment_pass=one,
            b409_x_partial_degrade=_f(0.0), b410_y_partial_degrade=_f(0.0), b411_z_partial_degrade=_f(0.0),
            imputed_error_mps=z3,
            b412_x_output_on=one, b413_y_output_on=one, b414_z_output_on=one,
            k_upper_mps=_f([64.0, 64.0, 64.0]), k_lower_mps=_f([-64.0, -64.0, -64.0]),
            b18_pipa_fail_insert=_f(0.0),
            pulse_mps=_f(PIPA_PULSE_MPS), computer_cycle_s=_f(2.0),
            imu_position_body_m=_f([5.6, 0.0, 0.9]), cg_position_body_m=_f([3.2, 0.0, 0.0]),
            lever_arm_simplified=_f(0.0),
        )

    def increment_pass(self) -> Array:
        return jnp.stack([self.b406_x_increment_pass, self.b407_y_increment_pass, self.b408_z_increment_pass])

    def partial_degrade(self) -> Array:
        return jnp.stack([self.b409_x_partial_degrade, self.b410_y_partial_degrade, self.b411_z_partial_degrade])

    def output_on(self) -> Array:
        return jnp.stack([self.b412_x_output_on, self.b413_y_output_on, self.b414_z_output_on])


@pytree_dataclass
class PipaState:
    """PIPA counters and the L-21 velocity (all (3,), platform x, y, z)."""

    accel_output_prev_mps2: Array
    """A/acc (L-20) at the previous sample (trapezoidal integration of L-21)."""
    velocity_mps: Array
    """V/acc (L-21), continuous, since the last re-initialisation."""
    counts: Array
    """Cumulative PIPA pulse counts (integer-valued float64); the LGC differences them."""
    remainder_mps: Array
    """Carried remainder below one pulse, in [0, pulse)."""
    cycle_dv_mps: Array
    """Increment accumulated in the current computer cycle."""
    cycle_time_s: Array
    """Time into the current computer cycle (scalar)."""
    limit_flags: Array
    """B12, B13, B14 of the last completed computer cycle."""

    @classmethod
    def zero(cls, accel_output_mps2: Array) -> "PipaState":
        z3 = jnp.zeros(3)
        return cls(jnp.asarray(accel_output_mps2, jnp.float64), z3, z3, z3, z3, _f(0.0), z3)


# --- lever arm --------------------------------------------------------------------------------

def lever_arm_accel_l2(omega_body_radps: Array, omega_dot_body_radps2: Array, imu_to_cg_body_m: Array) -> Array:
    """ΔA_B = −ω × (ω × d̄) − ω̇ × d̄ (L-2), d̄ from the IMU to the CG (L-25), body axes (m/s²)."""
    w, wd, d = omega_body_radps, omega_dot_body_radps2, imu_to_cg_body_m
    return -jnp.cross(w, jnp.cross(w, d)) - jnp.cross(wd, d)


def lever_arm_accel_l3(omega_body_radps: Array, imu_to_cg_body_m: Array) -> Array:
    """Simplified lever-arm term of (L-3): (ᾱ q², −ᾱ p q, γ̄ q²) (m/s²)."""
    p, q = omega_body_radps[..., 0], omega_body_radps[..., 1]
    a_bar, g_bar = imu_to_cg_body_m[..., 0], imu_to_cg_body_m[..., 2]
    return jnp.stack([a_bar * q * q, -a_bar * p * q, g_bar * q * q], -1)


def sensed_accel_body(ap: AccelParams, specific_force_body_mps2: Array, omega_body_radps: Array,
                      omega_dot_body_radps2: Array, cg_position_body_m: Array) -> Array:
    """A_B = F_B/m_L + ΔA_B (L-24) with d̄ = CG − IMU position (L-25); L-2 or L-3 per the switch."""
    d_bar = cg_position_body_m - ap.imu_position_body_m
    full = lever_arm_accel_l2(omega_body_radps, omega_dot_body_radps2, d_bar)
    simple = lever_arm_accel_l3(omega_body_radps, d_bar)
    return specific_force_body_mps2 + jnp.where(ap.lever_arm_simplified > 0.5, simple, full)


def resolve_to_platform(body_from_platform: Array, accel_body_mps2: Array) -> Array:
    """A_IMU = d'ᵀ A_B (L-23)."""
    return jnp.swapaxes(body_from_platform, -1, -2) @ accel_body_mps2


# --- error model and outputs --------------------------------------------------------------------

_CROSS1 = jnp.array([1, 2, 0])
_CROSS2 = jnp.array([2, 0, 1])


def accel_errors_mps2(ap: AccelParams, accel_platform_mps2: Array, delta_temp_degf: Array) -> Array:
    """ΔA/acc: the accelerometer error model (L-22), platform axes (m/s²)."""
    a = accel_platform_mps2
    c1, c2 = a[..., _CROSS1], a[..., _CROSS2]
    return (ap.bias_mps2 + ap.scale_factor * a + ap.second_order_per_mps2 * a * a
            + ap.cross_bias_1 * c1 + ap.cross_scale_1_per_mps2 * a * c1
            + ap.cross_bias_2 * c2 + ap.cross_scale_2_per_mps2 * a * c2
            + ap.temperature_mps2_per_degf * delta_temp_degf)


def accel_output_mps2(ap: AccelParams, accel_platform_mps2: Array, delta_temp_degf: Array, b320: Array) -> Array:
    """A/acc = B412…B414 (A_IMU + ΔA/acc) (L-20), gated by the PIPA reference B320 (noise: see pipa_step)."""
    out = accel_platform_mps2 + accel_errors_mps2(ap, accel_platform_mps2, delta_temp_degf)
    return ap.output_on() * b320 * out


def pipa_step(ap: AccelParams, s: PipaState, accel_output_mps2: Array, noise_dv_mps: Array,
              dt: Array, reset_velocity: Array) -> PipaState:
    """Advance the PIPAs over one frame (L-21, B406–B411, B12–B14).

    The frame's ∫A/acc dt is the trapezoid of the previous and the present sample; ``noise_dv_mps``
    is the integrated noise of (L-20) over the frame. ``reset_velocity`` (1) re-initialises V/acc
    (to be done "at the termination of each powered maneuver"); the pulse counters keep counting.
    """
    raw = 0.5 * (s.accel_output_prev_mps2 + accel_output_mps2) * dt + noise_dv_mps
    degrade = ap.partial_degrade() * ap.imputed_error_mps * dt / ap.computer_cycle_s
    dv = ap.increment_pass() * (raw + degrade)
    velocity = jnp.where(reset_velocity > 0.5, 0.0, s.velocity_mps) + dv
    total = s.remainder_mps + dv
    pulses = quantise_floor(total / ap.pulse_mps)      # derivative: the mean slope (numerics)
    counts = s.counts + pulses
    remainder = total - pulses * ap.pulse_mps
    cycle_dv = s.cycle_dv_mps + dv
    cycle_time = s.cycle_time_s + dt
    end = cycle_time >= ap.computer_cycle_s - 0.5 * dt
    flags_now = ((cycle_dv >= ap.k_upper_mps) | (cycle_dv <= ap.k_lower_mps)).astype(jnp.float64)
    flags = jnp.where(end, flags_now, s.limit_flags)
    cycle_dv = jnp.where(end, 0.0, cycle_dv)
    cycle_time = jnp.where(end, cycle_time - ap.computer_cycle_s, cycle_time)
    return PipaState(accel_output_prev_mps2=accel_output_mps2, velocity_mps=velocity, counts=counts,
                     remainder_mps=remainder, cycle_dv_mps=cycle_dv, cycle_time_s=cycle_time,
                     limit_flags=flags)


def pipa_fail_b18(ap: AccelParams, s: PipaState) -> Array:
    """B18 = B12 ∨ B13 ∨ B14 ∨ the instructor's insertion."""
    f = s.limit_flags
    return 1.0 - (1.0 - f[..., 0]) * (1.0 - f[..., 1]) * (1.0 - f[..., 2]) * (1.0 - ap.b18_pipa_fail_insert)
