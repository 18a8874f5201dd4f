"""Coupling Data Units of the IMU: digital read counters and the CDU malfunctions (B51–B53, B60).

Documentation §II.C: the CDUs transmit the three gimbal angles to the LGC. The seed's LMS takes
the angles straight from block L-10; here the CDU is a separate digital read counter per gimbal
of 2π/2¹⁶ rad per count (16-bit, [LGC] REFERENCES), kept apart from the analog gimbal angles so
the LGC reads what a CDU would give it: the analog angle quantised to the nearest count, modulo
2¹⁶ (angle in [0, 2π)).

Malfunctions (symbol table "(θ, ψ, φ)_CDU: disturbing function for simulating CDU malfunctions:
1) cos(θ−ψ) loss 2) fine error too high 3) coarse error too high 4) read counter failure 5) loss
of HVDC"; B51 MG-CDU fail, B52 IG-CDU fail ("TG" in the OCR), B53 OG-CDU fail, B60 "CDU (ISS)
fail" — "TSS" in the OCR — the IMU CDU fail discrete to the LGC):

* while B5x = 1 the CDU of that gimbal reads the analog angle plus a disturbing function
  δ(t) = offset + rate · (time since insertion). Presets (``cdu_malfunction``):
  cos(θ−ψ) loss → offset π (the tracking loop nulls on the false zero of sin(θ−ψ));
  fine error too high → a small standing offset (default 1°); coarse error too high → a large
  one (default 20°) or a runaway rate; read-counter failure → the counter holds its last value;
* loss of HVDC (no seed number): every CDU counter reads 0;
* B60 = B51 ∨ B52 ∨ B53 ∨ HVDC loss.

The seed itself places the CDU disturbing rates in the Euler-rate equations (L-13: "+ B52 θ̇_CDU",
"+ B53 φ̇_CDU", and B51 ψ̇_CDU by symmetry), i.e. it turns the platform, because its LMS has no
separate counter. ``disturbs_platform = 1`` selects that literal placement (the rates then drive
the drift Euler angles; the offsets and the hold are not applied to the counter).

Gimbal order everywhere: (inner θ about platform Y, middle ψ, outer φ about body X).
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from lemsim.numerics import quantise_round
from lemsim.pytree import pytree_dataclass, replace

Array = jnp.ndarray

CDU_COUNTS_PER_REV = 65536.0
CDU_LSB_RAD = 2.0 * math.pi / CDU_COUNTS_PER_REV


def _f(x) -> Array:
    return jnp.asarray(x, dtype=jnp.float64)


@pytree_dataclass
class CduParams:
    b51_mg_cdu_fail: Array
    """B51: middle-gimbal CDU failure inserted (1 = failed)."""
    b52_ig_cdu_fail: Array
    """B52: inner-gimbal CDU failure inserted (1 = failed)."""
    b53_og_cdu_fail: Array
    """B53: outer-gimbal CDU failure inserted (1 = failed)."""
    disturbance_offset_rad: Array
    """(3,) inner, middle, outer: constant part of the disturbing function (θ, ψ, φ)_CDU (rad)."""
    disturbance_rate_radps: Array
    """(3,) rate part of the disturbing function (rad/s), integrated from the insertion."""
    read_counter_hold: Array
    """(3,) read-counter failure: 1 = the counter of a failed CDU stops counting."""
    hvdc_loss: Array
    """Loss of HVDC to the CDUs (no seed number): every counter reads 0 and B60 is set."""
    disturbs_platform: Array
    """1 = the seed-literal placement: B51–B53 add the disturbing rates to the Euler rates (L-13)."""

    @classmethod
    def default(cls) -> "CduParams":
        z3 = _f([0.0, 0.0, 0.0])
        return cls(_f(0.0), _f(0.0), _f(0.0), z3, z3, z3, _f(0.0), _f(0.0))


def cdu_fail_vector(p: CduParams) -> Array:
    """(inner, middle, outer) failure booleans: (B52, B51, B53)."""
    return jnp.stack([p.b52_ig_cdu_fail, p.b51_mg_cdu_fail, p.b53_og_cdu_fail])


def wrap_two_pi(angle: Array) -> Array:
    """Angle in [0, 2π)."""
    return jnp.mod(angle, 2.0 * math.pi)


def angle_to_counts(angle_rad: Array) -> Array:
    """Nearest CDU count of an angle, modulo 2¹⁶ (integer-valued float64)."""
    return jnp.mod(quantise_round(wrap_two_pi(angle_rad) / CDU_LSB_RAD), CDU_COUNTS_PER_REV)


def counts_to_angle(counts: Array) -> Array:
    """CDU counts → angle in [0, 2π) (rad)."""
    return counts * CDU_LSB_RAD


def count_difference(new_counts: Array, old_counts: Array) -> Array:
    """Signed change between two CDU readings, wrapped to [−2¹⁵, 2¹⁵) counts (for the LGC)."""
    half = CDU_COUNTS_PER_REV / 2.0
    return jnp.mod(new_counts - old_counts + half, CDU_COUNTS_PER_REV) - half


def cdu_step(p: CduParams, counts_prev: Array, disturbance_prev: Array, gimbal_angles_rad: Array, dt: Array):
    """One frame of the three CDU read counters.

    Returns ``(counts, disturbance, b60)``: the new counts (inner, middle, outer), the integrated
    rate part of the disturbing functions, and the B60 (IMU CDU fail) discrete.
    """
    fail = cdu_fail_vector(p)
    literal = p.disturbs_platform
    disturbance = jnp.where(fail > 0.5, disturbance_prev + p.disturbance_rate_radps * dt, 0.0)
    on_counter = fail * (1.0 - literal)
    indicated = gimbal_angles_rad + on_counter * (p.disturbance_offset_rad + disturbance)
    counts = angle_to_counts(indicated)
    hold = on_counter * p.read_counter_hold
    counts = jnp.where(hold > 0.5, counts_prev, counts)
    counts = jnp.where(p.hvdc_loss > 0.5, 0.0, counts)
    b60 = 1.0 - (1.0 - fail[0]) * (1.0 - fail[1]) * (1.0 - fail[2]) * (1.0 - p.hvdc_loss)
    return counts, disturbance, b60


def cdu_euler_rate_disturbance(p: CduParams) -> Array:
    """Seed-literal CDU terms of (L-13) as Euler rates (θ̇, ψ̇, φ̇): B52 θ̇_CDU, B51 ψ̇_CDU, B53 φ̇_CDU."""
    fail = cdu_fail_vector(p)
    return p.disturbs_platform * fail * p.disturbance_rate_radps


_AXES = {"inner": 0, "middle": 1, "outer": 2}
_FAIL_FIELD = {0: "b52_ig_cdu_fail", 1: "b51_mg_cdu_fail", 2: "b53_og_cdu_fail"}


def cdu_malfunction(p: CduParams, gimbal: str, kind: str, magnitude: float | None = None) -> CduParams:
    """Insert one of the seed's five CDU malfunctions on one gimbal (a Python-side helper).

    ``gimbal``: "inner" | "middle" | "outer"; ``kind``: "cos_loss" | "fine_error" |
    "coarse_error" | "read_counter" | "hvdc_loss" | "clear". ``magnitude`` overrides the preset
    offset (rad) of the error kinds.
    """
    k = _AXES[gimbal]
    off = p.disturbance_offset_rad
    hold = p.read_counter_hold
    presets = {"cos_loss": math.pi, "fine_error": math.radians(1.0), "coarse_error": math.radians(20.0)}
    if kind == "clear":
        return replace(p, **{_FAIL_FIELD[k]: _f(0.0)}, disturbance_offset_rad=off.at[k].set(0.0),
                       read_counter_hold=hold.at[k].set(0.0), hvdc_loss=_f(0.0))
    if kind == "hvdc_loss":
        return replace(p, hvdc_loss=_f(1.0))
    if kind == "read_counter":
        return replace(p, **{_FAIL_FIELD[k]: _f(1.0)}, read_counter_hold=hold.at[k].set(1.0))
    if kind in presets:
        val = presets[kind] if magnitude is None else magnitude
        return replace(p, **{_FAIL_FIELD[k]: _f(1.0)}, disturbance_offset_rad=off.at[k].set(val))
    raise ValueError(f"cdu_malfunction: kind must be one of cos_loss, fine_error, coarse_error, "
                     f"read_counter, hvdc_loss, clear; got {kind!r}")
