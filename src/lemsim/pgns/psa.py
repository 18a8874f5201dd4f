"""Power and Servo Assembly (PSA): power-supply booleans, servo errors and the FIM (L-10a).

Documentation §II.B: "An independent model for PSA does not exist for LMS; the equivalent of
PSA modeling is implicitly included in the analytical IMU model." The PSA is therefore a set of
booleans that multiply terms of sheet L, plus the Failure Indicating Module.

Power supply booleans (symbol table, PSA; 1 = signal present):

    B323 = B584              +28 VDC operate     (B584: IMU OPR PWR AVAIL)
    B324 = B581              +28 VDC standby     (B581: IMU STANDBY PWR AVAIL)
    B320 = B300 B301 B323    28 V 3.2 kc 1 % IRIG and PIPA reference and gimbal servo amp ref.
    B321 = B303 B323         28 V 800 cps
    B322 = B323 B302         −28 VDC
    B325 = B321 B323 A0      28 V 800 cps, 0° phase of the two-phase supply (gyro spin motors)
    B326 = B321 B323 A90     28 V 800 cps, 90° phase of the two-phase supply

As the OCR reads them, B325 = B321 B323 and B326 = B325 B323, so B325 ≡ B326 ≡ B321 and neither
phase can be lost on its own. The two phases are made in the PSA from the one 800 cps supply
(the 90° phase through a phase-shifting network), so both depend on B321 and B323, not on each
other; A0 and A90 (``spin_phase0_available``, ``spin_phase90_available``, default 1) are the
malfunction booleans on each phase. With both at 1 the table is the seed's.

One phase lost (reconstruction, not in the seed): the gyro wheels are two-phase synchronous
(hysteresis) motors. With one phase gone the stator field is no longer rotating but pulsating,
i.e. two counter-rotating fields of half the amplitude; a wheel already at speed keeps turning
as a single-phase motor (it could not start from rest) with about half its pull-in torque, well
above the bearing and windage drag, so it stays close to synchronous speed and its angular
momentum H (and with it the gyro torquer scale factor) changes little; the backward field adds a
torque ripple at twice the supply frequency. What the system sees is therefore the FIM: "loss of
either or both of gyro spin supply" sets B330 (§II.B.1, L-10a), and the seed's disturbing
function θ1(t)… of L-13, gated by (1 − B325 B326), moves the platform as the instructor sets
it. Both phases lost: the wheels run down, the same two effects.

B322 (−28 VDC) and B324 (+28 VDC standby) gate, in this model (reconstruction; the seed's power
destination figure II-4-1 is lost in the OCR):

* B322 supplies the six PSA amplifiers (gimbal servo and coarse-align) with B320 and B321: without
  it neither the coarse-align slew nor the fine align (the servo amplifiers follow the torqued
  gyros: "the gimbal servo amplifiers are used for IMU fine alignment", L.3330) runs, and the
  θ3(t)… disturbance of L-13 ("servo or coarse-align amplifiers lost") acts, its gate becoming
  1 − B320 B321 B322;
* B324 keeps the IMU temperature controller (heaters) powered: the return toward nominal
  temperature (``TemperatureParams.recovery_rate_per_s``) needs B324 as well as B321.

Servo-error malfunction (not in the seed): ``servo_error_bias_vrms`` is added to each servo
error, so an instructor can trip B327–B329 (and B330) without a gimbal rate.

B300–B303 are the LGC timing signals (3.2 kpps, its feedback, 25.6 kpps, 800 pps), "for future
use" in the seed: here params defaulting to 1 so an instructor can remove them. B584 and B581
are, in this model, the crew's IMU OPERATE / STANDBY power switches (``ImuCommands``) times a
power-available malfunction boolean in params.

Servo errors (§II.B.2.c, L-10a): e_y, e_m, e_o (inner, middle, outer) = K_y, K_m, K_o times the
magnitude of the inner, middle, outer gimbal rate — "simplified servo motor transfer functions
relating IMU gimbal rates to servo amplifier output; servo motor lags neglected".

Failure Indicating Module (L-10a): B330 ("IMU fail" discrete to the LGC) is the logical OR of

    B328 (e_y ≥ 5.5 V rms), B329 (e_m ≥ 5.5 V rms), B327 (e_o ≥ 5.5 V rms),
    loss of the gyro spin supply (B325 or B326 absent), loss of the 3.2 kc supply (B320 absent).

The symbol table writes this "B328 + B329 + B327 + B320 + B325 + B326" (the bars over the power
booleans are lost in the OCR). During cage the seed deactivates L-10a (§II.A.1.b), so B330 = 0
while caged.
"""

from __future__ import annotations

import jax.numpy as jnp

from lemsim.pytree import pytree_dataclass

Array = jnp.ndarray


def _f(x) -> Array:
    return jnp.asarray(x, dtype=jnp.float64)


@pytree_dataclass
class PsaParams:
    b300_3k2_pps_timing: Array
    """B300: 3.2 kpps (four phases) timing for the 3.2 kc 28 V IRIG & PIPA supply (1 = present)."""
    b301_3k2_feedback: Array
    """B301: 3.2 kc feedback from the IMU to the 3.2 kc supply, amplitude control (1 = present)."""
    b302_25k6_pps_sync: Array
    """B302: 25.6 kpps synchronising signal for the −28 VDC (1 = present)."""
    b303_800_pps: Array
    """B303: 800 pps (0 and π phase) for the 28 V 800 cps 1 % supply (1 = present)."""
    operate_power_available: Array
    """Malfunction boolean on B584 (IMU OPR PWR AVAIL): 0 removes operate power whatever the switch."""
    standby_power_available: Array
    """Malfunction boolean on B581 (IMU STANDBY PWR AVAIL)."""
    k_inner_vrms_per_radps: Array
    """K_y: inner-gimbal servo error per rad/s of inner gimbal rate (V rms·s/rad). Assumed 5.0, so
    5.5 V rms is reached at 1.1 rad/s (63 °/s), above the seed's 20 °/s emergency rate."""
    k_middle_vrms_per_radps: Array
    """K_m: middle-gimbal servo error per rad/s of middle gimbal rate."""
    k_outer_vrms_per_radps: Array
    """K_o: outer-gimbal servo error per rad/s of outer gimbal rate."""
    fim_threshold_vrms: Array
    """Servo error at which the FIM trips (L-10a): 5.5 V rms."""
    spin_phase0_available: Array
    """A0: malfunction boolean on the 0° phase of the two-phase spin supply (B325); 0 = phase lost."""
    spin_phase90_available: Array
    """A90: malfunction boolean on the 90° phase of the two-phase spin supply (B326); 0 = phase lost."""
    servo_error_bias_vrms: Array
    """(3,) inner, middle, outer: servo-error malfunction added to e_y, e_m, e_o (V rms); 0 = none."""

    @classmethod
    def default(cls) -> "PsaParams":
        one = _f(1.0)
        return cls(one, one, one, one, one, one, _f(5.0), _f(5.0), _f(5.0), _f(5.5),
                   spin_phase0_available=one, spin_phase90_available=one,
                   servo_error_bias_vrms=_f([0.0, 0.0, 0.0]))


@pytree_dataclass
class PsaPower:
    """The PSA power booleans of one frame (1 = present)."""

    b320: Array
    b321: Array
    b322: Array
    b323: Array
    b324: Array
    b325: Array
    b326: Array


def psa_power(p: PsaParams, operate_switch: Array, standby_switch: Array) -> PsaPower:
    """Power-supply booleans B320–B326 from IMU operate and standby power (PSA symbol table)."""
    b584 = operate_switch * p.operate_power_available
    b581 = standby_switch * p.standby_power_available
    b323 = b584
    b324 = b581
    b320 = p.b300_3k2_pps_timing * p.b301_3k2_feedback * b323
    b321 = p.b303_800_pps * b323
    b322 = b323 * p.b302_25k6_pps_sync
    b325 = b321 * b323 * p.spin_phase0_available
    b326 = b321 * b323 * p.spin_phase90_available
    return PsaPower(b320=b320, b321=b321, b322=b322, b323=b323, b324=b324, b325=b325, b326=b326)


def servo_errors_vrms(p: PsaParams, gimbal_rates_radps: Array) -> Array:
    """(e_y, e_m, e_o): servo error signals of the inner, middle, outer gimbal servos (L-10a), plus
    the servo-error malfunction ``servo_error_bias_vrms``."""
    k = jnp.stack([p.k_inner_vrms_per_radps, p.k_middle_vrms_per_radps, p.k_outer_vrms_per_radps])
    return k * jnp.abs(gimbal_rates_radps) + p.servo_error_bias_vrms


def failure_indicating_module(p: PsaParams, servo_errors: Array, power: PsaPower, caged: Array):
    """(B327, B328, B329, B330) of the FIM (L-10a).

    B328: inner (e_y), B329: middle (e_m), B327: outer (e_o) servo error ≥ threshold; B330 the IMU
    fail discrete: any of them, or gyro spin supply lost (B325·B326 = 0), or 3.2 kc lost (B320 = 0).
    L-10a is deactivated while caged (§II.A.1.b): every output is 0 then.
    """
    active = 1.0 - caged
    over = (servo_errors >= p.fim_threshold_vrms).astype(jnp.float64) * active
    b328, b329, b327 = over[..., 0], over[..., 1], over[..., 2]
    spin_lost = 1.0 - power.b325 * power.b326
    ref_lost = 1.0 - power.b320
    any_fail = 1.0 - (1.0 - b327) * (1.0 - b328) * (1.0 - b329) * (1.0 - spin_lost) * (1.0 - ref_lost)
    b330 = any_fail * active
    return b327, b328, b329, b330
