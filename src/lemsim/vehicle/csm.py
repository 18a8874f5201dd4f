"""True motion of the CSM: two-body Kepler motion about a spherical Moon (stands in for sheet B).

The seed's CSM moves on a conic ("ENTER LOOP B-20 WITH t AND r_CM", sheet N; midcourse
sheets), and sheet B, which would state it, is not in the excerpt. Here the CSM's true state
is the two-body solution (B-20) of :func:`lemsim.lgc.kepler.kepler_universal` about a
point-mass Moon (μ = ``MU_M3PS2``), in the M frame.

The LEM's truth flies the Moon's degree-2 field (:mod:`lemsim.world.gravity`); the CSM's does
not, by choice: here the CSM is a line of sight and a range (AOT sightings, telemetry),
propagated in closed form from its epoch (exact, drift-free, cheap). The choice is not small
for rendezvous: J2 regresses a 60 nmi near-equatorial orbit's node by ≈ 1.2° a day, and from
the same initial state an orbit under the field parts from the conic by 6.3 km (J2 alone),
8.3 km (J2 and C22 fixed) and 7.5 km (C22 turning with the Moon) after one 7,136-s orbit at 60 nmi
(measured: RK4 of ``world.gravity.gravity_m`` against :func:`csm_state_at`, session 23). So a
scenario with program 3 (the LGC's rendezvous) is refused unless its gravity is spherical
(``sim/scenario.py``); integrating the CSM under the LEM's field would lift that.

No accumulation drift: :class:`CsmState` keeps the osculating state at a reference epoch and
the time elapsed since it; each :func:`csm_update` propagates *from the epoch* (not from the
previous frame), so calling it every frame, every N frames or once gives the same answer to
rounding (elliptic intervals are reduced modulo the period inside Kepler, so long runs cost
nothing extra). The only accumulated quantity is the elapsed-time sum; its rounding after a
10-hour run at 20 Hz is ~1e-6 s (millimetres along track). :func:`csm_rebase` moves the epoch
to the current state; :func:`csm_apply_delta_v` does that and adds an impulse.

CSM attitude (:class:`CsmAttitude`, carried in :class:`CsmState`; ids ``CSM-n`` are this
project's labels, docs/equations.md). The seed's CSM is a point; the rendezvous radar's
transponder and the docking target sit on a body, so the CSM has a small attitude state, set by
the scenario (``[csm.attitude]``) and never changed by the dynamics:

* (CSM-1) inertial hold: body_from_M = C, constant, ω = 0;
* (CSM-2) orbital-rate local-horizontal hold: body_from_M = C · L(r, v), L the CSM's local
  vertical / local horizontal (``frames.lvlh_from_m``: X up, Z along the horizontal velocity),
  so the body turns at the orbital rate ω = r × v / |r|² (exact for any conic: the LVLH frame's
  rate about the orbit normal);
* (CSM-3) a body-fixed point d (body axes, from the CSM's centre): r_d = r + Cᵀ d,
  v_d = v + ω × (Cᵀ d) — the RR transponder (the RR ranges and tracks it, ``sim/step.py``) and
  the docking target.

The offsets are chosen, not from a public drawing (none found): body X along the CSM's long axis
toward the CM apex, origin at the CSM's centre of mass, taken ≈ 3.5 m aft of the CM–SM
interface (an 11 m stack, the SM's propellant low after LOI and TEI reserves). Docking target
(the probe tip) 7.5 m forward on the axis: 3.5 m to the interface, 3.2 m of CM, 0.8 m of probe;
transponder antenna (4.0, 0.0, 1.9) m, on the CM's aft rim (base radius 1.95 m). Without an
``[csm.attitude]`` section the CSM is the old point (inertial hold, both offsets zero).

Everything is a jnp function of the pytree: jit-, vmap- and jacfwd-safe.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from lemsim.frames import dcm_to_quat, lvlh_from_m
from lemsim.lgc.conics import state_from_apsides
from lemsim.lgc.kepler import kepler_universal
from lemsim.pytree import pytree_dataclass, replace
from lemsim.world.moon import MU_M3PS2, RADIUS_M

Array = jnp.ndarray


ATTITUDE_INERTIAL, ATTITUDE_LOCAL_HORIZONTAL = 0.0, 1.0
#: the chosen offsets (module docstring): docking target and RR transponder, body axes, m
DOCKING_TARGET_BODY_M = (7.5, 0.0, 0.0)
TRANSPONDER_BODY_M = (4.0, 0.0, 1.9)


@pytree_dataclass
class CsmAttitude:
    """The CSM's attitude hold (array leaves, constant during a run): ``mode`` 0 inertial hold
    (CSM-1), 1 orbital-rate local-horizontal hold (CSM-2); ``body_from_ref`` (3, 3) the body from
    M (inertial hold) or from the CSM's LVLH (local-horizontal hold); ``transponder_body_m`` and
    ``docking_target_body_m`` (3,) from the CSM's centre, body axes (CSM-3)."""

    mode: Array
    body_from_ref: Array
    transponder_body_m: Array
    docking_target_body_m: Array

    @classmethod
    def point(cls) -> "CsmAttitude":
        """The CSM as a point: inertial hold on the M axes, both offsets zero."""
        return cls(mode=jnp.zeros(()), body_from_ref=jnp.eye(3), transponder_body_m=jnp.zeros(3),
                   docking_target_body_m=jnp.zeros(3))


@pytree_dataclass
class CsmState:
    """CSM true motion, M frame (Moon-centred inertial)."""

    position_m: Array            # (3,) current position
    velocity_mps: Array          # (3,) current velocity
    epoch_position_m: Array      # (3,) osculating position at the reference epoch
    epoch_velocity_mps: Array    # (3,) osculating velocity at the reference epoch
    time_since_epoch_s: Array    # () time elapsed since the reference epoch
    attitude: CsmAttitude = dataclasses.field(default_factory=CsmAttitude.point)  # CSM-1 … CSM-3


def csm_from_state(position_m, velocity_mps) -> CsmState:
    """A CSM state whose reference epoch is now."""
    r = jnp.asarray(position_m, dtype=jnp.float64)
    v = jnp.asarray(velocity_mps, dtype=jnp.float64)
    return CsmState(position_m=r, velocity_mps=v, epoch_position_m=r, epoch_velocity_mps=v,
                    time_since_epoch_s=jnp.zeros(r.shape[:-1], dtype=jnp.float64))


def csm_from_apsides(perilune_altitude_m, apolune_altitude_m, inclination_rad, raan_rad,
                     arg_perilune_rad, true_anomaly_rad, mu=MU_M3PS2,
                     moon_radius_m=RADIUS_M) -> CsmState:
    """A CSM on the lunar orbit with the given perilune/apolune altitudes above ``R_M``
    (the Apollo parking orbit is ≈ 60 nmi circular, ../shared/REFERENCES.md [ALSJ])."""
    r, v = state_from_apsides(moon_radius_m + jnp.asarray(perilune_altitude_m, jnp.float64),
                              moon_radius_m + jnp.asarray(apolune_altitude_m, jnp.float64),
                              inclination_rad, raan_rad, arg_perilune_rad, true_anomaly_rad, mu)
    return csm_from_state(r, v)


def csm_state_at(state: CsmState, dt_ahead_s, mu=MU_M3PS2):
    """CSM ``(position_m, velocity_mps)`` ``dt_ahead_s`` after the current time (negative: before),
    without changing ``state`` — the seed's "advance the CSM state vector by t_s" (B-20)."""
    t = state.time_since_epoch_s + dt_ahead_s
    return kepler_universal(state.epoch_position_m, state.epoch_velocity_mps, t, mu)


def csm_update(state: CsmState, dt, mu=MU_M3PS2) -> CsmState:
    """Advance the CSM's true motion by ``dt`` seconds (B-20), propagating from the epoch."""
    t = state.time_since_epoch_s + dt
    r, v = kepler_universal(state.epoch_position_m, state.epoch_velocity_mps, t, mu)
    return replace(state, position_m=r, velocity_mps=v, time_since_epoch_s=t)


def csm_rebase(state: CsmState) -> CsmState:
    """Make the current state the new reference epoch (same motion, same attitude hold)."""
    return replace(csm_from_state(state.position_m, state.velocity_mps), attitude=state.attitude)


def csm_apply_delta_v(state: CsmState, delta_v_mps) -> CsmState:
    """An impulsive velocity change (M frame) now; the epoch moves to now (attitude hold kept)."""
    return replace(csm_from_state(state.position_m, state.velocity_mps + jnp.asarray(delta_v_mps, jnp.float64)),
                   attitude=state.attitude)


def csm_body_from_m(att: CsmAttitude, r, v):
    """The CSM's attitude body_from_M at its state (r, v): CSM-1 or CSM-2."""
    return jnp.where(att.mode > 0.5, att.body_from_ref @ lvlh_from_m(r, v), att.body_from_ref)


def csm_rate_m(att: CsmAttitude, r, v):
    """The CSM's angular velocity (M axes): 0 in inertial hold, r × v/|r|² in local-horizontal hold."""
    return jnp.where(att.mode > 0.5, jnp.cross(r, v) / jnp.dot(r, r), 0.0)


def csm_point(att: CsmAttitude, r, v, offset_body_m):
    """(CSM-3) Position and velocity (M) of the body-fixed point ``offset_body_m``."""
    d = csm_body_from_m(att, r, v).T @ offset_body_m
    return r + d, v + jnp.cross(csm_rate_m(att, r, v), d)


def csm_attitude_channels(att: CsmAttitude, r, v, lem_position_m) -> dict:
    """Telemetry of the CSM's attitude (``CSM_ATTITUDE_CHANNELS``)."""
    c = csm_body_from_m(att, r, v)
    q = dcm_to_quat(c)
    w_b = c @ csm_rate_m(att, r, v)
    tr, _ = csm_point(att, r, v, att.transponder_body_m)
    dk, _ = csm_point(att, r, v, att.docking_target_body_m)
    out = {"csm.attitude_mode": att.mode,
           "csm.transponder_range_m": jnp.linalg.norm(tr - lem_position_m),
           "csm.docking_target_range_m": jnp.linalg.norm(dk - lem_position_m)}
    for i, a in enumerate("wxyz"):
        out[f"csm.attitude_q_{a}"] = q[i]
    for i, a in enumerate("xyz"):
        out[f"csm.body_rate_{a}_degps"] = w_b[i] * (180.0 / jnp.pi)
    return out


#: (name, unit, frame, description) of :func:`csm_attitude_channels`
CSM_ATTITUDE_CHANNELS: list[tuple[str, str, str, str]] = [
    ("csm.attitude_mode", "1", "-", "CSM attitude hold: 0 inertial (CSM-1), 1 orbital-rate local-horizontal (CSM-2)."),
    *[(f"csm.attitude_q_{a}", "1", "CSM B from M", f"CSM attitude quaternion (scalar first), {a.upper()} component")
      for a in "wxyz"],
    *[(f"csm.body_rate_{a}_degps", "deg/s", "CSM B", f"CSM body angular rate, {a.upper()} component")
      for a in "xyz"],
    ("csm.transponder_range_m", "m", "M", "Distance LEM CG to the CSM's RR transponder (CSM-3; what the RR ranges)."),
    ("csm.docking_target_range_m", "m", "M", "Distance LEM CG to the CSM's docking target (CSM-3)."),
]
