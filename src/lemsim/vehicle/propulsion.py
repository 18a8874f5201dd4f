"""LEM propulsion: DPS, APS and the 16 RCS jets (stands in for the seed's propulsion sheets).

Forces and torques are evaluated in body axes B (see ``mass.py`` for the origin). Each model is
a pure function of params and a few state leaves, so the executive can hold them inside RK4.

DPS (descent engine) — [LGC] and Klumpp's summary via ../shared/REFERENCES.md:
  * rated thrust 10,500 lbf (100 %); the throttle moves in 10–60 % and has a mechanical
    full-throttle position (FTP) at 93 % — 43,437 N, within 0.05 % of the LGC's FMAX
    43,454.7 N; commands are limited to [min, FTP] (keeping out of the 60–93 % band is the
    guidance's job, as in the LGC);
  * first-order throttle response with a 0.2 s lag;
  * exhaust velocity 2,955.9 m/s; the gimbal (trim) moves ±6° about body Y and Z at
    0.2 °/s (the gimbal drive actuator rate), thrust acting at the gimbal pivot.
APS (ascent engine): 3,500 lbf fixed, 3,030 m/s, on/off, only after staging; the thrust follows
the on/off command with a first-order response of time constant ``aps_response_s`` (0.2 s,
chosen: the public sources give no APS build-up or decay figure), so after the cut-off signal
the engine still delivers the tail-off impulse F·τ (N-47/N-51's tail-off; the LGC compensates it
with its pre-loaded ΔV_tail).
RCS: 4 quads of 4 jets, 100 lbf each, Isp 277 s, minimum pulse 14 ms. The quads sit on the
ascent stage on the ±Y±Z diagonals; each quad has an up-firing and a down-firing jet (force
along ∓X) and two side jets (force along the quad's Y and Z directions).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from lemsim.numerics import first_order_response, ordered_sum
from lemsim.pytree import pytree_dataclass, replace
from lemsim.units import DEG, G0, LBF

Array = jnp.ndarray


def _rcs_geometry(quad_x_m: float, quad_radius_m: float):
    """Positions (16, 3) and unit force directions (16, 3) of the jets, quads I..IV.

    Quad k sits at azimuth 45° + 90° k in the body Y-Z plane. Jet order in a quad: force +X,
    force −X, force along the quad's ±Y, force along the quad's ±Z (outward-tangential pair).
    """
    pos, dirs = [], []
    for k in range(4):
        az = np.deg2rad(45.0 + 90.0 * k)
        y, z = quad_radius_m * np.cos(az), quad_radius_m * np.sin(az)
        sy, sz = np.sign(y), np.sign(z)
        p = [quad_x_m, y, z]
        for d in ([1.0, 0, 0], [-1.0, 0, 0], [0, -sz * sy, 0], [0, 0, sy * sz]):
            pos.append(p)
            dirs.append(d)
    # side jets: fire so that opposite quads give pure roll (X) torque pairs
    return np.array(pos), np.array(dirs, dtype=float)


@pytree_dataclass
class PropulsionParams:
    dps_rated_thrust_n: Array       # 100 % throttle (10,500 lbf)
    dps_ftp: Array                  # full-throttle position, fraction of rated (0.93)
    dps_min_throttle: Array         # lowest throttle (0.10)
    dps_lag_s: Array                # first-order throttle lag (0.2 s)
    dps_exhaust_velocity_mps: Array  # 2,955.9 m/s [LGC]
    dps_pivot_m: Array              # (3,) gimbal pivot, body axes
    dps_gimbal_limit_rad: Array     # ±6°
    dps_gimbal_rate_radps: Array    # trim drive rate 0.2 °/s
    aps_thrust_n: Array             # 3,500 lbf
    aps_exhaust_velocity_mps: Array  # 3,030 m/s [LGC]
    aps_position_m: Array           # (3,) thrust point of the APS
    aps_response_s: Array           # first-order build-up / tail-off time constant (0.2 s, chosen)
    rcs_thrust_n: Array             # per jet, 100 lbf
    rcs_exhaust_velocity_mps: Array  # Isp 277 s
    rcs_min_pulse_s: Array          # 14 ms
    rcs_jet_position_m: Array       # (16, 3)
    rcs_jet_direction: Array        # (16, 3) unit force directions
    rcs_jet_enabled: Array          # (16,) 1 = jet healthy, 0 = failed off (malfunction)
    rcs_jet_stuck_on: Array         # (16,) 1 = jet stuck on (fires every frame; failed off wins)
    dps_failed: Array               # 1 = the DPS does not fire (or shuts down): no thrust
    dps_throttle_stuck: Array       # 1 = the throttle ignores its command and holds dps_stuck_throttle
    dps_stuck_throttle: Array       # the stuck throttle fraction (limited to [min, FTP]); default FTP
    aps_failed: Array               # 1 = the APS does not fire (or shuts down)

    @classmethod
    def default(cls) -> "PropulsionParams":
        f = lambda x: jnp.asarray(x, dtype=jnp.float64)
        pos, dirs = _rcs_geometry(quad_x_m=5.3, quad_radius_m=2.36)
        return cls(
            dps_rated_thrust_n=f(10_500.0 * LBF),
            dps_ftp=f(0.93),
            dps_min_throttle=f(0.10),
            dps_lag_s=f(0.2),
            dps_exhaust_velocity_mps=f(2955.9),
            dps_pivot_m=f([1.9, 0.0, 0.0]),
            dps_gimbal_limit_rad=f(6.0 * DEG),
            dps_gimbal_rate_radps=f(0.2 * DEG),
            aps_thrust_n=f(3_500.0 * LBF),
            aps_exhaust_velocity_mps=f(3030.0),
            aps_position_m=f([3.6, 0.0, 0.0]),
            aps_response_s=f(0.2),
            rcs_thrust_n=f(100.0 * LBF),
            rcs_exhaust_velocity_mps=f(277.0 * G0),
            rcs_min_pulse_s=f(0.014),
            rcs_jet_position_m=f(pos),
            rcs_jet_direction=f(dirs),
            rcs_jet_enabled=jnp.ones(16),
            rcs_jet_stuck_on=jnp.zeros(16),
            dps_failed=f(0.0),
            dps_throttle_stuck=f(0.0),
            dps_stuck_throttle=f(0.93),
            aps_failed=f(0.0),
        )


def dps_throttle_limit(p: PropulsionParams, command):
    """Commanded throttle fraction limited to the engine's [min, FTP] range.

    The FTP stop passes the command's derivative on top of its own (:func:`_ftp_stop`): the LGC's
    full-throttle command (FMAX / rated, 93.04 %) lies just above the engine's stop (93 %) and is a
    constant, so the only derivative it carries is the switch time's saltation
    (:func:`lemsim.numerics.event_select`: the cycle's mean command moving as the switch moves),
    which a clip's zero slope would cut — the throttle's returns to the FTP had no derivative.
    A command held above the stop with a derivative of its own (a dispersed manual throttle over
    93 %) would pass it too."""
    return _ftp_stop(jnp.maximum(command, p.dps_min_throttle), p.dps_ftp)


@jax.custom_jvp
def _ftp_stop(command, stop):
    return jnp.minimum(command, stop)


@_ftp_stop.defjvp
def _ftp_stop_jvp(primals, tangents):
    command, stop = primals
    d_command, d_stop = tangents
    above = command > stop
    return jnp.minimum(command, stop), jnp.where(above, d_stop, 0.0) + d_command


def dps_target_throttle(p: PropulsionParams, dps_on, command, staged):
    """The throttle the DPS moves toward: the limited command, or the stuck value while
    ``dps_throttle_stuck``; 0 when off, staged or failed (``dps_failed``)."""
    cmd = dps_throttle_limit(p, jnp.where(p.dps_throttle_stuck > 0.5, p.dps_stuck_throttle, command))
    return dps_on * cmd * (1.0 - staged) * (1.0 - p.dps_failed)


def aps_firing(p: PropulsionParams, aps_on):
    """APS on command as the engine fires it: 0 while ``aps_failed``."""
    return aps_on * (1.0 - p.aps_failed)


def rcs_duty(p: PropulsionParams, duty):
    """Jet duty of a frame with the jet malfunctions: stuck-on jets fire the whole frame, failed-off
    jets (``rcs_jet_enabled`` 0) never."""
    return jnp.where(p.rcs_jet_stuck_on > duty, p.rcs_jet_stuck_on, duty) * p.rcs_jet_enabled  # max; a tie: duty's derivative


def dps_throttle_response(p: PropulsionParams, actual, command, dt):
    """First-order 0.2 s lag, exact over a frame with the command held."""
    target = dps_throttle_limit(p, command)
    return target + (actual - target) * jnp.exp(-dt / p.dps_lag_s)


def aps_thrust_response(p: PropulsionParams, level, command, dt):
    """APS thrust level (fraction of rated) over one frame with the on/off ``command`` held:
    first-order response of time constant τ = ``aps_response_s``, exact over the frame.

    Returns (level at the end of the frame, frame-mean level); the mean drives the dynamics.
    After a cut-off from full thrust the remaining impulse is F·τ (the tail-off), the closed
    form the LGC's tail-off compensation uses (N-47, N-51).
    """
    return first_order_response(level, command, dt, p.aps_response_s)


def dps_gimbal_response(p: PropulsionParams, gimbal, command, dt):
    """Trim gimbal (pitch about Y, roll about Z) driven at constant rate toward the command."""
    target = jnp.clip(command, -p.dps_gimbal_limit_rad, p.dps_gimbal_limit_rad)
    step = p.dps_gimbal_rate_radps * dt
    return gimbal + jnp.clip(target - gimbal, -step, step)


def dps_thrust_direction(gimbal):
    """Unit thrust direction in body axes for gimbal angles (δ_y about Y, δ_z about Z).

    δ_y > 0 tips the thrust toward −Z (pitch trim), δ_z > 0 toward +Y (roll trim) — right-hand
    rotations of the +X thrust axis about body Y and Z.
    """
    dy, dz = gimbal[0], gimbal[1]
    return jnp.stack([jnp.cos(dy) * jnp.cos(dz), jnp.cos(dy) * jnp.sin(dz), -jnp.sin(dy)])


def gimbal_through(pivot_m, point_m):
    """Gimbal angles (δ_y, δ_z) that aim the thrust from the pivot through a point (the CG).

    The exact inverse of :func:`dps_thrust_direction` for u ∥ d = point − pivot:
    −sin δy = d_z/|d|, tan δz = d_y/d_x.
    """
    d = point_m - pivot_m
    dy = jnp.arctan2(-d[..., 2], jnp.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2))
    dz = jnp.arctan2(d[..., 1], d[..., 0])
    return jnp.stack([dy, dz], -1)


def dps_trim_command(p: PropulsionParams, cg_m):
    """Gimbal angles that point the thrust through the true CG (the GDA trim target)."""
    return gimbal_through(p.dps_pivot_m, cg_m)


def rcs_pulse_on_times(p: PropulsionParams, requested_s):
    """Jet on-times honouring the minimum pulse: 0 stays 0, anything shorter becomes 14 ms; a
    negative request is 0. A zero request is passed on as itself, so that its derivative (the
    DAP's derivative model, DAP-9) reaches the jets."""
    return jnp.where(requested_s > 0.0, jnp.maximum(requested_s, p.rcs_min_pulse_s),
                     jnp.where(requested_s < 0.0, 0.0, requested_s))


def rcs_direct_requests(p: PropulsionParams, deflection, translation, dt_s):
    """(16,) jet on-time requests (s) of the hand controllers wired straight to the jets (no
    DAP: a scenario without the LGC). ``deflection`` (3,): the attitude controller per body
    axis, −1 … +1 (a dead band of 0.05): each jet whose torque about that axis (about the quad
    centre, ``rcs_jet_position_m`` mean) has the deflection's sign and at least half the largest
    jet torque about it fires for ``|deflection|·dt_s`` of the frame. ``translation`` (3,): the
    translation controller per body axis, −1/0/+1: the jets whose thrust points that way
    (direction component over 0.5, as the DAP's translation select) fire the whole frame."""
    pos = p.rcs_jet_position_m
    d = p.rcs_jet_direction
    torque = jnp.cross(pos - jnp.mean(pos, axis=0), d)                       # (16, 3)
    main = jnp.abs(torque) >= 0.5 * jnp.max(jnp.abs(torque), axis=0, keepdims=True)
    sign = jnp.sign(torque) * main
    defl = jnp.where(jnp.abs(deflection) >= 0.05, jnp.clip(deflection, -1.0, 1.0), 0.0)
    rot = jnp.max(jnp.where(sign * jnp.sign(defl) > 0.5, jnp.abs(defl) * dt_s, 0.0), axis=1)
    plus = (translation > 0.5)[None, :] & (d > 0.5)
    minus = (translation < -0.5)[None, :] & (d < -0.5)
    trans = jnp.where(jnp.any(plus | minus, axis=1), dt_s, 0.0)
    return jnp.maximum(rot, trans)


@pytree_dataclass
class HeldForces:
    """The engines' forces over one frame with the controls held, about the body origin: each
    engine's body-axis force (N) and its moment Σ r × F about the origin (N m), and the
    propellant flows (kg/s). :func:`about_cg` gives force and torque about any CG from them: the
    jets' torque about a CG c is Σ (r_j − c) × F_j = Σ r_j × F_j − c × Σ F_j, so the 16 jets are
    summed once a frame, not at every RK4 stage (whose CG moves with the propellant)."""

    force_dps: Array
    force_aps: Array
    force_rcs: Array
    moment_dps: Array
    moment_aps: Array
    moment_rcs: Array
    dps_flow: Array
    aps_flow: Array
    rcs_flow: Array


def held_forces(p: PropulsionParams, dps_thrust_fraction, dps_gimbal, aps_on, rcs_duty, staged) -> HeldForces:
    """The forces and origin moments of a frame's held controls: ``dps_thrust_fraction`` the
    actual throttle (0 when the engine is off), ``rcs_duty`` the fraction (0–1) of the frame each
    jet is on."""
    on_descent = 1.0 - staged
    f_dps = on_descent * dps_thrust_fraction * p.dps_rated_thrust_n
    force_dps = f_dps * dps_thrust_direction(dps_gimbal)
    f_aps = aps_on * staged * p.aps_thrust_n
    force_aps = f_aps * jnp.array([1.0, 0.0, 0.0])
    f_jets = p.rcs_thrust_n * rcs_duty * p.rcs_jet_enabled            # (16,)
    force_jets = f_jets[:, None] * p.rcs_jet_direction                 # (16, 3)
    return HeldForces(
        force_dps=force_dps, force_aps=force_aps, force_rcs=ordered_sum(force_jets),
        moment_dps=jnp.cross(p.dps_pivot_m, force_dps), moment_aps=jnp.cross(p.aps_position_m, force_aps),
        moment_rcs=ordered_sum(jnp.cross(p.rcs_jet_position_m, force_jets)),
        dps_flow=f_dps / p.dps_exhaust_velocity_mps, aps_flow=f_aps / p.aps_exhaust_velocity_mps,
        rcs_flow=ordered_sum(f_jets) / p.rcs_exhaust_velocity_mps)


def about_point(h: HeldForces, c_m) -> HeldForces:
    """The held forces with each engine's moment taken about the body point ``c_m`` instead of
    the origin: Σ (r − c) × F = Σ r × F − c × Σ F."""
    return replace(h, moment_dps=h.moment_dps - jnp.cross(c_m, h.force_dps),
                   moment_aps=h.moment_aps - jnp.cross(c_m, h.force_aps),
                   moment_rcs=h.moment_rcs - jnp.cross(c_m, h.force_rcs))


def engine_sums(h: HeldForces, dps=1.0, aps=1.0, rcs=1.0):
    """(force_b, torque_b about the point ``h``'s moments are about, dps_flow, aps_flow,
    rcs_flow), each engine scaled by its factor (the dynamics' propellant-left switches: 0 once a
    tank is dry)."""
    return (dps * h.force_dps + aps * h.force_aps + rcs * h.force_rcs,
            dps * h.moment_dps + aps * h.moment_aps + rcs * h.moment_rcs,
            dps * h.dps_flow, aps * h.aps_flow, rcs * h.rcs_flow)


def about_cg(h: HeldForces, cg_m, dps=1.0, aps=1.0, rcs=1.0):
    """(force_b, torque_b about ``cg_m``, dps_flow, aps_flow, rcs_flow) of the held forces, each
    engine scaled by its factor: :func:`engine_sums` of :func:`about_point`."""
    return engine_sums(about_point(h, cg_m), dps, aps, rcs)


def forces_and_torques(p: PropulsionParams, cg_m, dps_thrust_fraction, dps_gimbal, aps_on,
                       rcs_duty, staged):
    """Body-axis force (N), torque about the CG (N m) and propellant flows (kg/s):
    :func:`about_cg` of :func:`held_forces`. Returns (force_b, torque_b, dps_flow, aps_flow,
    rcs_flow)."""
    return about_cg(held_forces(p, dps_thrust_fraction, dps_gimbal, aps_on, rcs_duty, staged), cg_m)
