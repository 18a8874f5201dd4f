"""LGC powered descent guidance — the seed's sheet M (LED-440-3, seed lines ~1566–1800).

Pure functions over pytrees, float64, branch-free (``jnp.where``) and with fixed iteration
counts, so everything here runs under ``jit``, ``vmap`` and ``jacfwd``. The OCR of sheet M is
partly garbled; what could not be read is reconstructed from the physics the sheet states in
words and from its symbol table. The step-by-step reconstruction is in
``docs/descent_derivation.md``; each function's docstring says which seed box it implements.
Equation ids ``M-PDn`` are this project's labels for the boxes of sheet M (the OCR lost the
sheet's own box numbers); ``docs/equations.md`` maps them to functions and tests.

Guidance frame G
----------------
G is the LGC's *landing platform* frame (the desired platform R, REFSMMAT, of the descent):
**Moon-centred and inertial**, X through the landing site at the nominal landing time (the
seed's t*, "defines the platform orientation based on the nominal position of the desired
landing site at landing"), Z downrange (in the approach plane, perpendicular to X, toward the
direction of flight), Y = Z × X crossrange (to the right looking downrange). At zero attitude
the LEM body axes (+X thrust, +Z forward, +Y right) coincide with G. Why inertial and
Moon-centred: the IMU stable member is inertial and the LGC's state vector (X, Y, Z, Ẋ, Ẏ, Ż)
is kept in platform coordinates from the Moon's centre — the seed's gravity compensation
μ X / r³ and its IMU altitude h = X − R*_M are written in exactly these coordinates. The
Moon's rotation enters only where the surface matters: the site moves in G at ω × r (so the
targets are taken where the site will be T_GO seconds ahead), and end velocities, hover and
touchdown velocities are relative to the surface (v_inertial = v_rel + ω × r).

Site axes (up, cross, down): at the (moving) landing site, up = site/|site|, down = the
approach azimuth reference projected on the local horizontal, cross = down × up. They coincide
with G's (X, Y, Z) at the nominal site and landing time. Targets in :class:`DescentTargets` are
given in site axes relative to the site; a landing-site redesignation moves the site and turns
the approach azimuth, and so moves every phase-2 and hover target with it (the seed's new hover
conditions and rotated hover velocities).

Phases (``GuidanceState.phase``, stored as float so jacfwd can pass through the state):
0 inactive, 1 braking (phase 1), 2 visibility (phase 2), 3 hover approach (constant
deceleration to the hover point), 4 vertical descent (constant sink rate, lateral velocities
nulled), 5 touchdown (engine off).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import jax
import jax.numpy as jnp

from lemsim import units
from lemsim.frames import euler_to_dcm
from lemsim.numerics import event_select, safe_norm, value_with_derivative
from lemsim.pytree import pytree_dataclass, replace, static_field, tree_where
from lemsim.world import moon

PHASE_INACTIVE = 0.0
PHASE_BRAKING = 1.0
PHASE_VISIBILITY = 2.0
PHASE_HOVER_APPROACH = 3.0
PHASE_VERTICAL_DESCENT = 4.0
PHASE_TOUCHDOWN = 5.0

TGO_FLOOR_S = 1.0e-3     # coefficient formulas are evaluated at max(T_GO, this)

# DPS figures (../shared/REFERENCES.md, [LGC] and the Klumpp summary). FMAX is the thrust at the
# full-throttle position (FTP) [LGC FMAXPOS]. The LGC commands thrust (Luminary: throttle pulses of
# FEXTRA/4096 = 12.53 N, THROTTLE_CONTROL_ROUTINES), which the engine turns into its own fraction
# of its rated 10,500 lbf (vehicle/propulsion.py), so the fractions here are of that same rating:
# the FTP is FMAX / 10,500 lbf = 93.04 % (REFERENCES: "≈ 92–94 %"). The engine's mechanical stop
# (PropulsionParams.dps_ftp, 93 % = 43,437 N) limits a full-throttle command, as the hardware stop
# does Luminary's FLATOUT ("a stop in the throttle hardware provides the upper [bound]").
DPS_FTP_THRUST_N = 43_454.7
DPS_RATED_THRUST_N = 10_500.0 * units.LBF
DPS_FTP_FRACTION = DPS_FTP_THRUST_N / DPS_RATED_THRUST_N
#: cycles of required thrust the guidance keeps for the throttle switch's time derivative
CROSSING_WINDOW_MAX = 4


def _f64(x):
    return jnp.asarray(x, dtype=jnp.float64)


def push_recent(recent, value):
    """The window ``recent`` (newest last) with ``value`` appended and its oldest entry dropped."""
    return jnp.concatenate([recent[1:], jnp.reshape(value, (1,))])


# --- small vector helpers (NaN-safe under jacfwd) -------------------------------------------------

def _unit(v):
    n = safe_norm(v)
    return v / jnp.where(n > 0.0, n, 1.0)[..., None]


def rotate_by_rotation_vector(v, w):
    """Rotate vector ``v`` (active, right hand) by the rotation vector ``w`` (axis × angle, rad).

    Rodrigues' formula in a form that is smooth at ``w = 0``:
    v + sinc(θ) (w × v) + ½ sinc²(θ/2) (w × (w × v)), θ = |w|.
    """
    theta = safe_norm(w)
    a = jnp.sinc(theta / jnp.pi)
    b = 0.5 * jnp.sinc(theta / (2.0 * jnp.pi)) ** 2
    wxv = jnp.cross(w, v)
    return v + a[..., None] * wxv + b[..., None] * jnp.cross(w, wxv)


def site_axes(site_g, downrange_ref_g):
    """``g_from_site``: columns (up, cross, down) of the site axes in G components.

    up = site/|site|; down = ``downrange_ref_g`` projected on the local horizontal, normalised;
    cross = down × up (so (up, cross, down) is right-handed like G's (X, Y, Z)).
    """
    up = _unit(site_g)
    down = _unit(downrange_ref_g - jnp.sum(downrange_ref_g * up, -1, keepdims=True) * up)
    cross = jnp.cross(down, up)
    return jnp.stack([up, cross, down], -1)


def lunar_gravity(position_g, mu=moon.MU_M3PS2):
    """Spherical gravity g = −μ r / r³ (the LGC's model; the seed's g_X, g_Y, g_Z)."""
    r = safe_norm(position_g)
    r = jnp.where(r > 0.0, r, 1.0)
    return -mu * position_g / (r ** 3)[..., None]


# --- pytrees ----------------------------------------------------------------------------------------

@pytree_dataclass
class PhaseTarget:
    """Desired end state of one powered-descent phase (the seed's (X, Y, Z, Ẋ, Ẏ, Ż)_D1, _D2).

    Fields (site axes up/cross/down relative to the landing site, SI):
    ``position_m`` end position; ``velocity_mps`` end velocity relative to the surface;
    ``acceleration_mps2`` end net (thrust + gravity) acceleration — the linear law meets it
    implicitly when the end state was pre-determined from it (see
    :func:`phase2_start_state`); it is kept for documentation and for building targets;
    ``tgo_min_s`` the seed's (T_GO)min — below it the coefficients C_i and the attitude
    command are held; ``thrust_max_n`` / ``thrust_min_n`` the thrust limits of the phase
    (phase 1's maximum is the limit the regula-falsi T_GO is solved against).
    """

    position_m: jax.Array
    velocity_mps: jax.Array
    acceleration_mps2: jax.Array
    tgo_min_s: jax.Array
    thrust_max_n: jax.Array
    thrust_min_n: jax.Array


@pytree_dataclass
class ThrottleParams:
    """DPS throttle command bands ([LGC], Klumpp summary in ../shared/REFERENCES.md).

    The DPS is throttleable between ``min_fraction`` (10 %) and ``max_throttleable_fraction``
    (60 %) of ``rated_thrust_n``; above that only the full-throttle position ``ftp_fraction``
    (FMAX / rated ≈ 93.0 %) is used (the 60–93 % band is avoided). Hysteresis, as the flown throttle logic
    ([LGC] THROTTLE_CONTROL_ROUTINES, ../shared/REFERENCES.md): at the FTP the throttle stays
    there until the required fraction falls below ``ftp_exit_fraction`` — the lower edge of the
    avoided band, 60 % (throttle recovery); throttleable, it goes back to the FTP only when the
    requirement exceeds ``ftp_entry_fraction`` (the FTP itself, 93.0 %: a demand the throttle
    range cannot meet by a wide margin); in between it is clipped to the throttleable maximum.

    ``crossing_window_cycles`` (0, or 1 … ``CROSSING_WINDOW_MAX``) changes no value: the switch's
    time derivative takes the demand's slope over that many cycles
    (:func:`lemsim.numerics.event_select`), the period of the data that move the demand in steps;
    0 (default): the LGC's mixing period in cycles (``lgc.computer.crossing_window_cycles``: the
    seed's 8-s mixing, 4; the flown schedule mixes every cycle, 1); called outside the LGC, 0 is
    one cycle.
    """

    rated_thrust_n: jax.Array
    ftp_fraction: jax.Array
    min_fraction: jax.Array
    max_throttleable_fraction: jax.Array
    ftp_exit_fraction: jax.Array
    ftp_entry_fraction: jax.Array
    crossing_window_cycles: jax.Array = dataclasses.field(default_factory=lambda: _f64(0.0))


@pytree_dataclass
class DescentTargets:
    """Everything sheet M's guidance needs as data (a Monte Carlo dispersion is a vmap over it).

    Phase targets (site axes, see the module docstring): ``phase1`` (end of braking = start of
    the visibility phase, pre-determined from ``phase2`` by :func:`phase2_start_state`),
    ``phase2`` (end of the visibility phase, "ideally hover condition" — here the low gate from
    which the hover approach starts). ``tgo2_s`` the seed's T*_GO, the predetermined time to
    go of the visibility phase; ``phase2_start_thrust_accel_mps2`` the seed's a_T(0) (site
    axes), the desired thrust acceleration at the start of the visibility phase, used to
    pre-determine the phase-1 end conditions.

    Regula falsi (M-PD4): ``tgo_guess_s`` (the seed's 450 s), ``tgo_step_s`` (the seed's ΔT),
    ``margin_tolerance`` (the seed's δ_n tolerance), ``tgo_tolerance_s``; ``n_scan`` and
    ``n_refine`` are static iteration counts.

    Hover to touchdown (M-PD9): ``hover_altitude_m`` (h_HOV, where the constant deceleration
    ends and the constant sink begins), ``sink_rate_mps`` (ḣ during the vertical descent,
    negative down), ``contact_altitude_m`` (engine off: probe contact), ``sink_rate_gain_per_s``
    (vertical rate loop), ``lateral_velocity_gain_per_s`` (velocity nulling),
    ``lateral_position_gain_per_s2`` (optional position hold, 0 = the seed's "velocities
    nulled" only), ``hover_capture_m`` (horizontal distance below which the lateral
    constant-deceleration law gives way to nulling), ``max_lateral_accel_mps2`` (0.6 m/s² chosen:
    a hover tilt of atan(0.6/1.62) ≈ 20°; the earlier 2 m/s² asked for 51°, and 5 % of dispersed
    landings tipped back and forth in the vertical descent until the DPS ran dry);
    ``hover_translate_m`` (in the vertical descent, a site farther than this is first flown to at
    constant altitude, the seed's h_des = h_now; 30 m chosen) and ``hover_translate_speed_mps``
    (the translation's speed limit, 3 m/s chosen).

    Redesignation (M-PD10): ``window_reference_elevation_rad`` (elevation of the window-angle
    zero above body +Z toward +X; 0: angles measured down from +Z), ``redesignation_plane_up_m``
    (height above the site of the plane the line of sight is intersected with: 0 the surface,
    ``hover_altitude_m`` the seed's literal hover-plane form), ``redesignation_project_to_sphere``
    (1: put the new site on the sphere through the old one), ``redesignation_enabled`` (0/1).

    ``ftp_braking_fill`` (0/1): at the full-throttle position steer by :func:`fill_braking`
    (vertical and crossrange as commanded, braking takes the rest of the fixed thrust); 0: the
    thrust along the commanded a_T whatever its magnitude.
    """

    phase1: PhaseTarget
    phase2: PhaseTarget
    tgo2_s: jax.Array
    phase2_start_thrust_accel_mps2: jax.Array
    tgo_guess_s: jax.Array
    tgo_step_s: jax.Array
    margin_tolerance: jax.Array
    tgo_tolerance_s: jax.Array
    hover_altitude_m: jax.Array
    sink_rate_mps: jax.Array
    contact_altitude_m: jax.Array
    sink_rate_gain_per_s: jax.Array
    lateral_velocity_gain_per_s: jax.Array
    lateral_position_gain_per_s2: jax.Array
    hover_capture_m: jax.Array
    max_lateral_accel_mps2: jax.Array
    hover_translate_m: jax.Array
    hover_translate_speed_mps: jax.Array
    window_reference_elevation_rad: jax.Array
    redesignation_plane_up_m: jax.Array
    redesignation_project_to_sphere: jax.Array
    redesignation_enabled: jax.Array
    ftp_braking_fill: jax.Array
    throttle: ThrottleParams
    n_scan: int = static_field(default=100)
    n_refine: int = static_field(default=40)


@pytree_dataclass
class GuidanceCoefficients:
    """The seed's C1…C6: ``c_const`` = (C1, C3, C5), ``c_tgo`` = (C2, C4, C6), G axes."""

    c_const: jax.Array
    c_tgo: jax.Array


@pytree_dataclass
class NavInput:
    """What guidance reads from LGC navigation each cycle (all in G, SI).

    ``position_m``, ``velocity_mps``: the LGC's state vector (Moon-centred, inertial velocity);
    ``gravity_mps2``: the LGC's gravity at that position (:func:`lunar_gravity`, or a
    constant in tests); ``altitude_m``, ``altitude_rate_mps``: h and ḣ (IMU altitude h = X −
    R*_M, after landing-radar mixing); ``mass_kg``: the LGC's mass estimate (thrust limits →
    acceleration limits).
    """

    position_m: jax.Array
    velocity_mps: jax.Array
    gravity_mps2: jax.Array
    altitude_m: jax.Array
    altitude_rate_mps: jax.Array
    mass_kg: jax.Array


@pytree_dataclass
class GuidanceState:
    """LGC descent-guidance memory.

    ``phase`` (float code), ``t_s`` guidance clock since the site epoch, ``t_phase_s`` the
    seed's t (counted from the instant the C_i were (re)initialised), ``tgo0_s`` the seed's
    (T_GO)_0 (so T_GO = (T_GO)_0 − t), ``coeffs`` the held C_i, ``attitude_cmd_rad`` the
    (pitch θ, yaw ψ, roll φ) thrust-direction command (YZX sequence, G → body),
    ``at_ftp`` (0/1) throttle at the full-throttle position, ``site_epoch_g`` /
    ``downrange_epoch_g`` the landing site and approach-azimuth reference in G at t_s = 0,
    ``omega_moon_g`` the Moon's rotation vector in G, ``tgo_converged`` (0/1) the regula-falsi
    convergence mask of the last initialisation. ``frame_g`` (columns up, cross, down in G: the
    flown law's held guidance frame) and ``t_start_s`` (guidance initialisation time) are the
    flown law's memory (``lgc/descent_flown.py``), left at their defaults by sheet M's law.
    """

    phase: jax.Array
    t_s: jax.Array
    t_phase_s: jax.Array
    tgo0_s: jax.Array
    coeffs: GuidanceCoefficients
    attitude_cmd_rad: jax.Array
    at_ftp: jax.Array
    site_epoch_g: jax.Array
    downrange_epoch_g: jax.Array
    omega_moon_g: jax.Array
    tgo_converged: jax.Array
    # memory of the flown (1969) law, lgc/descent_flown.py; unused by sheet M's law
    frame_g: jax.Array = dataclasses.field(default_factory=lambda: jnp.eye(3))
    t_start_s: jax.Array = dataclasses.field(default_factory=lambda: jnp.zeros(()))
    # the required thrust (N) of the last CROSSING_WINDOW_MAX cycles, newest last (0: none yet), for
    # the throttle switch's time derivative
    thrust_required_recent_n: jax.Array = dataclasses.field(
        default_factory=lambda: jnp.zeros(CROSSING_WINDOW_MAX))

    @property
    def thrust_required_prev_n(self):
        """The last cycle's required thrust (N)."""
        return self.thrust_required_recent_n[-1]

    @property
    def tgo_s(self):
        """T_GO = (T_GO)_0 − t (M-PD3)."""
        return self.tgo0_s - self.t_phase_s


@pytree_dataclass
class GuidanceOutput:
    """One guidance cycle's commands and telemetry (G axes)."""

    phase: jax.Array
    tgo_s: jax.Array
    thrust_accel_cmd_mps2: jax.Array       # a_T (vector, G)
    thrust_cmd_n: jax.Array                # what the throttle command gives
    thrust_required_n: jax.Array           # m |a_T|
    throttle: jax.Array                    # fraction of rated thrust
    attitude_cmd_rad: jax.Array            # (θ, ψ, φ)
    body_from_g_cmd: jax.Array             # commanded attitude matrix
    attitude_hold: jax.Array               # 0/1: T_GO < (T_GO)min, command held
    engine_off: jax.Array                  # 0/1
    target_position_g: jax.Array           # r_D of the phase (phases 1, 2), else hover point
    target_velocity_g: jax.Array


# --- defaults ---------------------------------------------------------------------------------------

def phase2_start_state(end_position, end_velocity, end_accel, start_accel, tgo):
    """Pre-determine the start of a linear-acceleration phase from its end (M-PD7).

    With the net acceleration linear in time from ``start_accel`` (t = 0) to ``end_accel``
    (t = T), integrating backward from the end state gives
    v(0) = v(T) − T (a0 + aT)/2 and r(0) = r(T) − v(0) T − T² (2 a0 + aT)/6.
    This is how the seed's note "phase 1 desired values … are computed and stored … based on
    prescribed hover conditions" and the symbol a_T(0) ("used to pre-determine the desired
    phase 1 powered flight end conditions") are read. Returns (position, velocity).
    """
    v0 = end_velocity - tgo * (start_accel + end_accel) / 2.0
    r0 = end_position - v0 * tgo - tgo ** 2 * (2.0 * start_accel + end_accel) / 6.0
    return r0, v0


def default_throttle() -> ThrottleParams:
    return ThrottleParams(
        rated_thrust_n=_f64(DPS_RATED_THRUST_N),
        ftp_fraction=_f64(DPS_FTP_FRACTION),
        min_fraction=_f64(0.10),
        max_throttleable_fraction=_f64(0.60),
        ftp_exit_fraction=_f64(0.60),
        ftp_entry_fraction=_f64(DPS_FTP_FRACTION),
    )


def default_descent_targets(
    low_gate_altitude_ft: float = 410.0,
    low_gate_sink_fps: float = 10.0,
    low_gate_forward_fps: float = 60.0,
    high_gate_altitude_ft: float = 7129.0,
    high_gate_sink_fps: float = 125.0,
    hover_altitude_ft: float = 100.0,
    sink_rate_fps: float = 3.0,
    contact_altitude_ft: float = 5.6,
    phase2_thrust_accel_mps2: float = 2.6,
    site_radius_m: float = moon.RADIUS_M,
    mu: float = moon.MU_M3PS2,
) -> DescentTargets:
    """Apollo 11 figures set into the seed's 1965 structure (../shared/REFERENCES.md).

    * Phase-2 end ("ideally hover condition") = the Apollo 11 low gate: 410 ft, ḣ = −10 ft/s,
      60 ft/s forward. Its downrange offset is chosen so that the hover approach (constant
      deceleration, M-PD9) reaches the hover altitude and the site together: the vertical
      channel needs t = 2 (h_LG − h_HOV)/(|ḣ_LG| + |ḣ_sink|), the forward channel then covers
      d = v_fwd t / 2. Its end acceleration is that constant deceleration (smooth hand-over).
    * T*_GO from the high gate (7,129 ft, ḣ = −125 ft/s): with the vertical net acceleration
      linear from a0 to the end value a2 the phase satisfies
      (a2/6) T² − ((v1 + 2 v2)/3) T − (r1 − r2) = 0 (vertical channel), solved for T.
    * a_T(0) = ``phase2_thrust_accel_mps2`` in magnitude (2.6 m/s² ≈ 52 % of rated thrust at
      ≈ 9,000 kg — inside the throttleable band, as Apollo 11 had throttled down before high
      gate); its vertical part follows from the vertical channel, the rest brakes.
    * Phase-1 end = phase-2 start by :func:`phase2_start_state` (M-PD7).
    * Hover altitude 100 ft, sink rate 3 ft/s (the Apollo P66 default rate increment), contact
      at 5.6 ft (the LM's 67-inch probes), (T_GO)min 10 s in both phases (a chosen value: the
      coefficients grow as 1/T_GO² near the end).
    * Thrust limits: phase 1 FMAX = FTP thrust 43,454.7 N [LGC]; phase 2 the 60 % throttleable
      limit; minimum 10 % of rated.
    """
    ft = units.FT
    g_site = mu / site_radius_m ** 2
    h_lg, h_hov = low_gate_altitude_ft * ft, hover_altitude_ft * ft
    vs_lg, vs_s, vf_lg = low_gate_sink_fps * ft, sink_rate_fps * ft, low_gate_forward_fps * ft
    t_app = 2.0 * (h_lg - h_hov) / (vs_lg + vs_s)
    d_lg = vf_lg * t_app / 2.0
    a2_up = (vs_lg ** 2 - vs_s ** 2) / (2.0 * (h_lg - h_hov))
    a2_dn = -vf_lg ** 2 / (2.0 * d_lg)
    # vertical channel: solve for T*_GO
    r1, v1 = high_gate_altitude_ft * ft, -high_gate_sink_fps * ft
    r2, v2 = h_lg, -vs_lg
    qa, qb, qc = a2_up / 6.0, -(v1 + 2.0 * v2) / 3.0, -(r1 - r2)
    tgo2 = (-qb + math.sqrt(qb * qb - 4.0 * qa * qc)) / (2.0 * qa) if qa != 0 else -qc / qb
    a0_up = 2.0 * (v2 - v1) / tgo2 - a2_up
    thrust_up = a0_up + g_site
    thrust_dn = -math.sqrt(max(phase2_thrust_accel_mps2 ** 2 - thrust_up ** 2, 0.0))
    a_t0 = jnp.array([thrust_up, 0.0, thrust_dn])
    a0_net = jnp.array([a0_up, 0.0, thrust_dn])
    p2_pos = jnp.array([h_lg, 0.0, -d_lg])
    p2_vel = jnp.array([-vs_lg, 0.0, vf_lg])
    p2_acc = jnp.array([a2_up, 0.0, a2_dn])
    p1_pos, p1_vel = phase2_start_state(p2_pos, p2_vel, p2_acc, a0_net, tgo2)
    rated = DPS_RATED_THRUST_N
    phase1 = PhaseTarget(position_m=p1_pos, velocity_mps=p1_vel, acceleration_mps2=a0_net,
                         tgo_min_s=_f64(10.0), thrust_max_n=_f64(DPS_FTP_THRUST_N),
                         thrust_min_n=_f64(0.10 * rated))
    phase2 = PhaseTarget(position_m=p2_pos, velocity_mps=p2_vel, acceleration_mps2=p2_acc,
                         tgo_min_s=_f64(10.0), thrust_max_n=_f64(0.60 * rated),
                         thrust_min_n=_f64(0.10 * rated))
    return DescentTargets(
        phase1=phase1, phase2=phase2, tgo2_s=_f64(tgo2), phase2_start_thrust_accel_mps2=a_t0,
        tgo_guess_s=_f64(450.0), tgo_step_s=_f64(10.0), margin_tolerance=_f64(1e-12),
        tgo_tolerance_s=_f64(1e-9),
        hover_altitude_m=_f64(h_hov), sink_rate_mps=_f64(-vs_s),
        contact_altitude_m=_f64(contact_altitude_ft * ft),
        sink_rate_gain_per_s=_f64(0.5), lateral_velocity_gain_per_s=_f64(0.5),
        lateral_position_gain_per_s2=_f64(0.0), hover_capture_m=_f64(0.1),
        max_lateral_accel_mps2=_f64(0.6), hover_translate_m=_f64(30.0), hover_translate_speed_mps=_f64(3.0),
        window_reference_elevation_rad=_f64(0.0), redesignation_plane_up_m=_f64(0.0),
        redesignation_project_to_sphere=_f64(1.0), redesignation_enabled=_f64(1.0),
        ftp_braking_fill=_f64(1.0), throttle=default_throttle(),
    )


# --- M-PD1, M-PD2: coefficients and commanded thrust acceleration ------------------------------------

def guidance_coefficients(position, velocity, target_position, target_velocity, tgo):
    """C1…C6 (M-PD2) from the present state and the desired end state T_GO ahead.

    The net acceleration is linear in T_GO, a(t) = C_odd + C_even T_GO(t) per axis; meeting
    r(T) = r_D and v(T) = v_D (Δr = r_D − r − v T, Δv = v_D − v) gives
    C_odd = 4 Δv/T − 6 Δr/T² and C_even = 12 Δr/T³ − 6 Δv/T² (derivation:
    docs/descent_derivation.md §2). Vectors in G; ``tgo`` is floored at ``TGO_FLOOR_S``.
    """
    t = jnp.maximum(tgo, TGO_FLOOR_S)[..., None]
    dr = target_position - position - velocity * t
    dv = target_velocity - velocity
    return GuidanceCoefficients(c_const=4.0 * dv / t - 6.0 * dr / t ** 2,
                                c_tgo=12.0 * dr / t ** 3 - 6.0 * dv / t ** 2)


def commanded_thrust_acceleration(coeffs: GuidanceCoefficients, gravity, tgo):
    """a_T = −g + C_odd + C_even T_GO (M-PD1; the seed's a_TX = μX/r³ + C1 + C2 T_GO …)."""
    return -gravity + coeffs.c_const + coeffs.c_tgo * jnp.asarray(tgo)[..., None]


def initial_thrust_acceleration(position, velocity, target_position, target_velocity, gravity, tgo):
    """(a_T)_0 = a_T at the instant the C_i are computed: −g + 6 Δr/T² − 2 Δv/T (M-PD1, M-PD2)."""
    c = guidance_coefficients(position, velocity, target_position, target_velocity, tgo)
    return commanded_thrust_acceleration(c, gravity, jnp.maximum(tgo, TGO_FLOOR_S))


# --- M-PD4: regula falsi for (T_GO)_0 --------------------------------------------------------------

def regula_falsi_tgo(margin_fn: Callable, tgo_guess, tgo_step, n_scan: int, n_refine: int,
                     margin_tol=1e-12, tgo_tol=1e-9, tgo_floor=1.0):
    """The seed's regula-falsi search for (T_GO)_0 (M-PD4), fixed counts, convergence mask.

    ``margin_fn(T)`` is the seed's δ(T) (here :func:`tgo_margin`: δ = |(a_T)_0(T)|/a_max − 1,
    positive while the thrust the law asks for at the start exceeds the limit; in the braking
    regime the demand grows with T). The seed steps (T_GO)_n = T_GO − (n−1) ΔT down from the
    estimate (450 s) until δ_n ≥ 0 and δ_{n+1} ≤ 0, takes (T_GO)_n if δ_n = 0 and otherwise the
    false-position point (T_GO)_0 = (T_GO)_n − ΔT δ_n/(δ_n − δ_{n+1}). Here: ``n_scan`` grid
    points are stepped downward when δ(guess) ≥ 0 and upward when δ(guess) < 0, and the other
    way if that finds no sign change (a generalisation, so a guess on either side of the
    intended root still brackets it; from PDI δ has two roots, a short-T one that thrusts
    forward first and the braking one above the demand minimum — a guess above the demand
    minimum, like the seed's 450 s, gets the braking root), floored at ``tgo_floor``; the first
    sign change brackets the root; the seed's interpolation is then made ``n_refine`` times (Illinois-modified
    false position) inside the bracket, each step masked off once |δ| ≤ ``margin_tol`` or the
    bracket is narrower than ``tgo_tol``; ``n_refine = 1`` is the seed's single interpolation.
    Returns (T_GO = the latest false-position point, converged 0/1).
    """
    d0 = margin_fn(tgo_guess)
    k = jnp.arange(n_scan, dtype=jnp.float64)

    grids = jnp.maximum(tgo_guess + jnp.stack([-k, k]) * tgo_step, tgo_floor)   # (down, up)
    dgrids = jax.vmap(margin_fn)(grids.reshape(-1)).reshape(2, n_scan)

    def scan(grid, dgrid):
        change = (jnp.sign(dgrid[:-1]) != jnp.sign(dgrid[1:])) | (dgrid[:-1] == 0.0)
        i = jnp.argmax(change)
        return jnp.any(change), grid[i], dgrid[i], grid[i + 1], dgrid[i + 1], grid[-1]

    down, up = scan(grids[0], dgrids[0]), scan(grids[1], dgrids[1])
    prefer_down = d0 >= 0.0
    first = tree_where(prefer_down, down, up)
    second = tree_where(prefer_down, up, down)
    pick = tree_where(first[0], first, second)
    found, a, fa, b, fb, last = pick
    exact = fa == 0.0

    def body(_, carry):
        a, fa, b, fb, done = carry
        den = fb - fa
        c = b - fb * (b - a) / jnp.where(den != 0.0, den, 1.0)
        fc = margin_fn(c)
        opposite = jnp.sign(fc) != jnp.sign(fb)
        # Illinois: keep a bracket; halve the stale end's value when the same end repeats
        na = jnp.where(opposite, b, a)
        nfa = jnp.where(opposite, fb, 0.5 * fa)
        nb, nfb = c, fc
        ndone = done | (jnp.abs(fc) <= margin_tol) | (jnp.abs(nb - na) <= tgo_tol)
        keep = done
        return (jnp.where(keep, a, na), jnp.where(keep, fa, nfa),
                jnp.where(keep, b, nb), jnp.where(keep, fb, nfb), ndone)

    done0 = exact | ~found
    a, fa, b, fb, done = jax.lax.fori_loop(0, n_refine, body, (a, fa, b, fb, done0))
    tgo = jnp.where(exact, a, b)                # b: the latest false-position point
    tgo = jnp.where(found, tgo, last)
    converged = found & (exact | (jnp.minimum(jnp.abs(fa), jnp.abs(fb)) <= margin_tol)
                         | (jnp.abs(b - a) <= tgo_tol))
    # At convergence one Newton step with the slope held constant: the value moves by
    # −δ/δ' ≈ 0, and forward-mode derivatives become the implicit-function ones,
    # dT/dp = −(∂δ/∂p)/(∂δ/∂T), whatever path the iterations took.
    t_sg = jax.lax.stop_gradient(tgo)
    f_val, f_t = jax.jvp(margin_fn, (t_sg,), (jnp.ones_like(t_sg),))
    f_t = jax.lax.stop_gradient(f_t)
    ok = converged & (f_t != 0.0)
    tgo = jnp.where(ok, t_sg - f_val / jnp.where(ok, f_t, 1.0), tgo)
    return tgo, converged.astype(jnp.float64)


def tgo_margin(tgo, position, velocity, target_position_fn: Callable, gravity, accel_max):
    """δ(T) = |(a_T)_0(T)| / a_max − 1 (M-PD4 reconstruction; the thrust-limit condition).

    ``target_position_fn(T)`` returns (r_D, v_D) in G for an end time T ahead (the site moves
    with the Moon, so the target depends on T).
    """
    r_d, v_d = target_position_fn(tgo)
    a = initial_thrust_acceleration(position, velocity, r_d, v_d, gravity, tgo)
    return safe_norm(a) / accel_max - 1.0


# --- targets in G --------------------------------------------------------------------------------------

def site_at(state: GuidanceState, t):
    """(site, g_from_site) in G at guidance time ``t`` (the Moon turns the site with ω)."""
    w = state.omega_moon_g * t
    site = rotate_by_rotation_vector(state.site_epoch_g, w)
    down = rotate_by_rotation_vector(state.downrange_epoch_g, w)
    return site, site_axes(site, down)


def phase_target_g(target: PhaseTarget, state: GuidanceState, t_end):
    """r_D, v_D (inertial) in G of a phase whose end is at guidance time ``t_end``."""
    site, g_from_site = site_at(state, t_end)
    r_d = site + g_from_site @ target.position_m
    v_d = g_from_site @ target.velocity_mps + jnp.cross(state.omega_moon_g, r_d)
    return r_d, v_d


def _select_target(targets: DescentTargets, phase) -> PhaseTarget:
    two = phase >= PHASE_VISIBILITY
    return jax.tree_util.tree_map(lambda p1, p2: jnp.where(two, p2, p1), targets.phase1, targets.phase2)


# --- M-PD8: attitude command, throttle -------------------------------------------------------------

def thrust_direction_angles(thrust_accel_g):
    """The seed's thrust-direction angles (M-PD8): body +X along a_T, no roll.

    tan θ_t = −a_TZ / a_TX (pitch about Y), tan ψ_t = a_TY / (a_TX cos θ_t − a_TZ sin θ_t)
    (yaw about the new Z), φ_t = 0. With the YZX sequence (the IMU gimbal order of L-13) the
    body X axis of ``rot_x(φ) rot_z(ψ) rot_y(θ)`` is (cos θ cos ψ, sin ψ, −sin θ cos ψ) in G,
    which is â_T. Returns (θ, ψ, φ).
    """
    ax, ay, az = thrust_accel_g[..., 0], thrust_accel_g[..., 1], thrust_accel_g[..., 2]
    pitch = jnp.arctan2(-az, ax)
    yaw = jnp.arctan2(ay, ax * jnp.cos(pitch) - az * jnp.sin(pitch))
    return jnp.stack([pitch, yaw, jnp.zeros_like(pitch)], -1)


def body_from_guidance(attitude_rad):
    """``body_from_g`` of (θ, ψ, φ): rot_x(φ) rot_z(ψ) rot_y(θ) (sequence YZX)."""
    return euler_to_dcm(attitude_rad, "YZX")


def ftp_switch(thrust_required_n, at_ftp, p: ThrottleParams, thrust_required_recent_n):
    """The full-throttle switch of M-PD8: (at the FTP now, changed at this cycle, margin now,
    margin at the last cycle, margin ``crossing_window_cycles`` cycles ago). At the FTP
    (``at_ftp``): stay while f = F/F_rated ≥ ``ftp_exit_fraction``; else go there when
    f > ``ftp_entry_fraction``. The margins are f − the threshold that applies, now and with the
    past cycles' F (``thrust_required_recent_n``, newest last, or the last cycle's alone; a window
    not yet filled, an F of 0, gives the last cycle's), for the switch's time derivative
    (:func:`lemsim.numerics.event_select`)."""
    f = thrust_required_n / p.rated_thrust_n
    was_ftp = at_ftp > 0.5
    threshold = jnp.where(was_ftp, p.ftp_exit_fraction, p.ftp_entry_fraction)
    go_ftp = jnp.where(was_ftp, f >= p.ftp_exit_fraction, f > p.ftp_entry_fraction)
    recent = jnp.asarray(thrust_required_recent_n, dtype=f.dtype)
    if recent.ndim == 0:                        # only the last cycle's F given
        recent = jnp.zeros(CROSSING_WINDOW_MAX, f.dtype).at[-1].set(recent)
    n = jnp.clip(jnp.round(p.crossing_window_cycles), 1, CROSSING_WINDOW_MAX).astype(jnp.int32)
    f_window = recent[CROSSING_WINDOW_MAX - n]
    filled = f_window > 0.0
    f_window = jnp.where(filled, f_window, recent[-1])
    n = jnp.where(filled, n, 1)
    return (go_ftp, go_ftp != was_ftp, f - threshold, recent[-1] / p.rated_thrust_n - threshold,
            f_window / p.rated_thrust_n - threshold, n)


def throttle_command(thrust_required_n, at_ftp, p: ThrottleParams, thrust_required_recent_n=0.0):
    """DPS throttle inside its bands (M-PD8). Returns (throttle fraction, thrust N, at_ftp).

    At the FTP or not by :func:`ftp_switch`; below it the throttle is f = F/F_rated clipped to
    [``min_fraction``, ``max_throttleable_fraction``]. The derivative is the pathwise one; the
    guidance takes the switch time's derivative from :func:`ftp_thrust_vector`.
    """
    go_ftp = ftp_switch(thrust_required_n, at_ftp, p, thrust_required_recent_n)[0]
    f = thrust_required_n / p.rated_thrust_n
    throttle = jnp.where(go_ftp, p.ftp_fraction, jnp.clip(f, p.min_fraction, p.max_throttleable_fraction))
    return throttle, throttle * p.rated_thrust_n, go_ftp.astype(jnp.float64)


def ftp_thrust_vector(a_t, thrust_required_n, at_ftp, p: ThrottleParams, thrust_required_recent_n, mass_kg,
                      g_from_site, fill_enabled):
    """Throttle, thrust and thrust direction of M-PD8 with the FTP switch time's derivative.

    Returns ``(throttle, thrust N, at_ftp, a_dir)``: the values of :func:`throttle_command` and,
    at the full-throttle position with ``fill_enabled``, the direction of :func:`fill_braking`
    (a_T's direction otherwise). Their derivative is that of the thrust *vector* T = F û with the
    switch's time derivative (:func:`lemsim.numerics.event_select` on the vector: over the
    switching cycle the mean thrust gains (T_new − T_old) δt*/Δt, T_old what the other side of
    the switch would have given this cycle; δt* from the demand's slope over the last
    ``crossing_window_cycles``, since the 8-s altitude mixing moves it in steps), split into
    magnitude and direction. At the FTP the
    thrust's excess goes into braking, so a later throttle recovery changes the braking, not the
    climb: the magnitude's saltation alone, applied along the new direction, put it into the
    vertical (docs/performance.md, "Where the derivative leaves the Monte Carlo")."""
    throttle, thrust, at_ftp_new = throttle_command(thrust_required_n, at_ftp, p, thrust_required_recent_n)
    go, flipped, m_now, m_prev, m_window, n_window = ftp_switch(thrust_required_n, at_ftp, p,
                                                                thrust_required_recent_n)
    fill_on = fill_enabled & go
    a_dir = jnp.where(fill_on, fill_braking(a_t, thrust / mass_kg, g_from_site), a_t)
    # the vector on each side of the switch, as functions of the present inputs
    f_ftp = p.ftp_fraction * p.rated_thrust_n
    f_band = jnp.clip(thrust_required_n / p.rated_thrust_n, p.min_fraction, p.max_throttleable_fraction) \
        * p.rated_thrust_n
    u_ftp = _unit(jnp.where(fill_enabled, fill_braking(a_t, f_ftp / mass_kg, g_from_site), a_t))
    t_vec = event_select(go, flipped, f_ftp * u_ftp, f_band * _unit(a_t), m_now, m_prev, m_window, n_window)
    f_model = safe_norm(t_vec)
    scale = jax.lax.stop_gradient(safe_norm(a_dir) / jnp.maximum(f_model, 1e-9))
    return (value_with_derivative(throttle, f_model / p.rated_thrust_n),
            value_with_derivative(thrust, f_model), at_ftp_new,
            value_with_derivative(a_dir, t_vec * scale))


# --- M-PD9: hover to touchdown ---------------------------------------------------------------------

def constant_deceleration(distance, speed, end_speed=0.0):
    """Constant deceleration that takes ``speed`` to ``end_speed`` over ``distance``:
    a = (speed² − end_speed²) / (2 distance) (kinematics; the seed's ḧ = constant)."""
    return (speed ** 2 - end_speed ** 2) / (2.0 * jnp.maximum(distance, 1e-6))


def hover_to_touchdown_accel(targets: DescentTargets, phase, position_g, velocity_g, altitude,
                             altitude_rate, site_g, omega_g):
    """Net acceleration command (G) of the hover-to-touchdown logic (M-PD9).

    Vertical (along the site's up): phase 3 — constant deceleration from the present (h, ḣ)
    to ḣ = sink rate at h = h_HOV, ḧ = (ḣ² − ḣ_s²)/(2 (h − h_HOV)) while descending faster
    than the sink rate; phase 4 (and phase 3 once slower) — constant sink rate,
    ḧ = −K_s (ḣ − ḣ_s). Horizontal (surface-relative): phase 3 — constant deceleration along
    the horizontal line of sight to the hover point over the site, a = −s²/(2 d) ê with
    s the closing speed and d the distance (cross-track velocity nulled with K_v); within
    ``hover_capture_m`` of the point, moving away, or in phase 4 — velocities nulled,
    a = −K_v v_h + K_p e. The horizontal command is limited to ``max_lateral_accel_mps2``.
    The constant deceleration's height is taken as at least |ḣ|/K_s (the height descended in one
    time constant of the sink-rate loop), which bounds its demand by K_s |ḣ − ḣ_s| as h → h_HOV.
    """
    up = _unit(site_g)
    v_rel = velocity_g - jnp.cross(omega_g, position_g)
    v_h = v_rel - jnp.sum(v_rel * up, -1, keepdims=True) * up
    rel = site_g - position_g
    e = rel - jnp.sum(rel * up, -1, keepdims=True) * up          # LEM → hover point, horizontal
    d = safe_norm(e)
    e_hat = e / jnp.where(d > 0.0, d, 1.0)[..., None]
    s = jnp.sum(v_h * e_hat, -1)                                  # closing speed
    v_perp = v_h - s[..., None] * e_hat
    kv, kp = targets.lateral_velocity_gain_per_s, targets.lateral_position_gain_per_s2
    a_approach = -constant_deceleration(d, s)[..., None] * e_hat - kv * v_perp
    a_null = -kv * v_h + kp * e
    approach = (phase < PHASE_VERTICAL_DESCENT) & (d > targets.hover_capture_m) & (s > 0.0)
    # hover translation (M-PD9a): in the vertical descent, a site farther than hover_translate_m
    # is flown to at constant altitude (h_des = h_now) along the constant-deceleration speed
    # profile v = min(v_max, √(2 a d)), then velocities are nulled and the descent resumes
    translating = (phase == PHASE_VERTICAL_DESCENT) & (d > targets.hover_translate_m)
    v_des = jnp.minimum(targets.hover_translate_speed_mps,
                        jnp.sqrt(2.0 * 0.5 * targets.max_lateral_accel_mps2 * d))[..., None] * e_hat
    a_translate = -kv * (v_h - v_des)
    a_h = jnp.where(approach[..., None], a_approach, jnp.where(translating[..., None], a_translate, a_null))
    n_h = safe_norm(a_h)
    a_h = a_h * jnp.minimum(1.0, targets.max_lateral_accel_mps2 / jnp.where(n_h > 0, n_h, 1.0))[..., None]

    hs = targets.sink_rate_mps
    # the constant deceleration is not asked over less height than the LEM descends in one time
    # constant of the sink-rate loop (|ḣ| / K_s): there the demand is at most the loop's own
    # K_s |ḣ − ḣ_s|, instead of (ḣ² − ḣ_s²) / (2 Δh) growing without bound as Δh → 0 with a
    # small rate error left (dispersed runs went to full throttle 1 cm above h_HOV and flipped)
    dh_min = jnp.abs(altitude_rate) / targets.sink_rate_gain_per_s
    decel = constant_deceleration(jnp.maximum(altitude - targets.hover_altitude_m, dh_min), altitude_rate, hs)
    hdd_rate = -targets.sink_rate_gain_per_s * (altitude_rate - hs)
    use_decel = (phase < PHASE_VERTICAL_DESCENT) & (altitude_rate < hs) & (altitude > targets.hover_altitude_m)
    hdd_hold = -targets.sink_rate_gain_per_s * altitude_rate            # h_des = h_now: ḣ → 0
    hdd = jnp.where(use_decel, decel, jnp.where(translating, hdd_hold, hdd_rate))
    return hdd[..., None] * up + a_h


# --- phase logic and the 2 s guidance cycle ----------------------------------------------------------

def hover_thrust_acceleration(targets: DescentTargets, a_net_g, gravity_g, site_g, mass_kg):
    """Thrust acceleration a_T = a_net − g of the hover phases (M-PD9), its component along the
    site's up raised to at least the minimum-throttle acceleration F_min / m. A net command more
    downward than gravity (a fast climb, the sink-rate loop asking ḧ < −g) would otherwise point
    the thrust below the horizon and the DAP would turn the LEM over; the engine can only do its
    minimum thrust, upward."""
    up = _unit(site_g)
    a_t = a_net_g - gravity_g
    a_min = targets.throttle.min_fraction * targets.throttle.rated_thrust_n / mass_kg
    lift = jnp.maximum(a_min - jnp.sum(a_t * up, -1), 0.0)
    return a_t + lift[..., None] * up


def phase_switch(targets: DescentTargets, phase, tgo, altitude):
    """Phase switches (M-PD6): 1 → 2 when T_GO ≤ 0 (the seed's "start visibility phase,
    defined when T_GO = 0"); 2 → 3 when T_GO ≤ 0 (the phase-2 end, hover conditions);
    3 → 4 at h ≤ h_HOV; 4 → 5 at h ≤ contact altitude. One switch per call.
    Returns (new phase, reinitialise-coefficients flag)."""
    p = phase
    to2 = (p == PHASE_BRAKING) & (tgo <= 0.0)
    to3 = (p == PHASE_VISIBILITY) & (tgo <= 0.0)
    to4 = (p == PHASE_HOVER_APPROACH) & (altitude <= targets.hover_altitude_m)
    to5 = (p == PHASE_VERTICAL_DESCENT) & (altitude <= targets.contact_altitude_m)
    new = jnp.where(to2, PHASE_VISIBILITY, jnp.where(to3, PHASE_HOVER_APPROACH,
                    jnp.where(to4, PHASE_VERTICAL_DESCENT, jnp.where(to5, PHASE_TOUCHDOWN, p))))
    return new, to2


def initial_tgo(targets: DescentTargets, state: GuidanceState, nav: NavInput, target: PhaseTarget):
    """(T_GO)_0 by the seed's regula falsi against the phase's thrust limit (M-PD4)."""
    accel_max = target.thrust_max_n / nav.mass_kg

    def tfn(T):
        return phase_target_g(target, state, state.t_s + T)

    def margin(T):
        return tgo_margin(T, nav.position_m, nav.velocity_mps, tfn, nav.gravity_mps2, accel_max)

    return regula_falsi_tgo(margin, targets.tgo_guess_s, targets.tgo_step_s, targets.n_scan,
                            targets.n_refine, targets.margin_tolerance, targets.tgo_tolerance_s)


def initialize_guidance(targets: DescentTargets, nav: NavInput, site_epoch_g, downrange_epoch_g,
                        omega_moon_g, t_s=0.0, tgo0_s=None) -> GuidanceState:
    """Phase-1 initiation (PDI): (T_GO)_0 by regula falsi (M-PD4), C_i computed (M-PD2).

    ``site_epoch_g`` / ``downrange_epoch_g``: landing site and downrange reference in G at
    guidance time 0; ``t_s`` the present guidance time. ``tgo0_s`` given → used instead of the
    regula falsi (tests, or a phase flown with a prescribed T_GO).
    """
    zeros = jnp.zeros(3)
    state = GuidanceState(
        phase=_f64(PHASE_BRAKING), t_s=_f64(t_s), t_phase_s=_f64(0.0), tgo0_s=_f64(0.0),
        coeffs=GuidanceCoefficients(zeros, zeros), attitude_cmd_rad=zeros, at_ftp=_f64(1.0),
        site_epoch_g=_f64(site_epoch_g), downrange_epoch_g=_f64(downrange_epoch_g),
        omega_moon_g=_f64(omega_moon_g), tgo_converged=_f64(1.0))
    if tgo0_s is None:
        tgo0, conv = initial_tgo(targets, state, nav, targets.phase1)
    else:
        tgo0, conv = _f64(tgo0_s), _f64(1.0)
    r_d, v_d = phase_target_g(targets.phase1, state, state.t_s + tgo0)
    c = guidance_coefficients(nav.position_m, nav.velocity_mps, r_d, v_d, tgo0)
    a = commanded_thrust_acceleration(c, nav.gravity_mps2, tgo0)
    return replace(state, tgo0_s=tgo0, coeffs=c, attitude_cmd_rad=thrust_direction_angles(a),
                   tgo_converged=conv)


def guidance_cycle(targets: DescentTargets, state: GuidanceState, nav: NavInput, dt):
    """One LGC descent-guidance cycle (every ``dt`` = 2 s): M-PD3, M-PD5, M-PD6, M-PD1/2,
    M-PD8, M-PD9. ``nav`` is the LGC's state at the new cycle time. Returns (state, output).

    1. t advances by dt, T_GO = (T_GO)_0 − t (M-PD3).
    2. Phase switch (M-PD6); at 1 → 2 (T_GO)_0 := T*_GO and t := 0 (the seed: "(T_GO)_0 is
       replaced by T*_GO, t is reinitialised").
    3. Phases 1, 2: targets T_GO ahead; C_i recomputed from the present state unless
       T_GO < (T_GO)min (M-PD5: "do not command C_i when T_GO < (T_GO)min": the last C_i are
       held and a_T keeps following the linear law with the held C_i); the attitude command is
       held below (T_GO)min too ((T_GO)min "maintains constant vehicle attitude").
    4. Phases 3, 4: a_T = a_net − g from :func:`hover_to_touchdown_accel`, kept upward by
       :func:`hover_thrust_acceleration`. Phase 5: engine off.
    5. Attitude (M-PD8) and throttle bands.
    """
    t = state.t_s + dt
    t_phase = state.t_phase_s + dt
    tgo = state.tgo0_s - t_phase
    phase, reinit = phase_switch(targets, state.phase, tgo, nav.altitude_m)
    tgo0 = jnp.where(reinit, targets.tgo2_s, state.tgo0_s)
    t_phase = jnp.where(reinit, 0.0, t_phase)
    tgo = tgo0 - t_phase
    st = replace(state, phase=phase, t_s=t, t_phase_s=t_phase, tgo0_s=tgo0)

    powered = (phase == PHASE_BRAKING) | (phase == PHASE_VISIBILITY)
    target = _select_target(targets, phase)
    r_d, v_d = phase_target_g(target, st, t + jnp.maximum(tgo, 0.0))
    c_new = guidance_coefficients(nav.position_m, nav.velocity_mps, r_d, v_d, tgo)
    update = powered & ((tgo >= target.tgo_min_s) | reinit)
    coeffs = tree_where(update, c_new, state.coeffs)
    a_guid = commanded_thrust_acceleration(coeffs, nav.gravity_mps2, jnp.maximum(tgo, 0.0))

    site_now, _ = site_at(st, t)
    a_net_hover = hover_to_touchdown_accel(targets, phase, nav.position_m, nav.velocity_mps,
                                           nav.altitude_m, nav.altitude_rate_mps, site_now,
                                           st.omega_moon_g)
    hover = (phase == PHASE_HOVER_APPROACH) | (phase == PHASE_VERTICAL_DESCENT)
    engine_off = (phase == PHASE_TOUCHDOWN) | (phase == PHASE_INACTIVE)
    a_hover = hover_thrust_acceleration(targets, a_net_hover, nav.gravity_mps2, site_now, nav.mass_kg)
    a_t = jnp.where(powered, a_guid, jnp.where(hover, a_hover, 0.0))

    hold = (powered & ~update) | engine_off
    f_req = nav.mass_kg * safe_norm(a_t)
    # at the full-throttle position the thrust is what the DPS gives, not what was asked: steer so
    # the vertical and crossrange components are the commanded ones and braking takes the rest
    _, g_from_site = site_at(st, t)
    throttle, thrust, at_ftp, a_dir = ftp_thrust_vector(a_t, f_req, state.at_ftp, targets.throttle,
                                                        state.thrust_required_recent_n, nav.mass_kg, g_from_site,
                                                        powered & (targets.ftp_braking_fill > 0.5))
    throttle = jnp.where(engine_off, 0.0, throttle)
    thrust = jnp.where(engine_off, 0.0, thrust)
    att = jnp.where(hold, state.attitude_cmd_rad, thrust_direction_angles(a_dir))
    tgt_pos = jnp.where(powered, r_d, site_now)
    tgt_vel = jnp.where(powered, v_d, jnp.cross(st.omega_moon_g, site_now))
    new_state = replace(st, coeffs=coeffs, attitude_cmd_rad=att, at_ftp=at_ftp,
                        thrust_required_recent_n=push_recent(state.thrust_required_recent_n, f_req))
    out = GuidanceOutput(phase=phase, tgo_s=jnp.where(powered, tgo, 0.0), thrust_accel_cmd_mps2=a_t,
                         thrust_cmd_n=thrust, thrust_required_n=f_req, throttle=throttle,
                         attitude_cmd_rad=att, body_from_g_cmd=body_from_guidance(att),
                         attitude_hold=hold.astype(jnp.float64),
                         engine_off=engine_off.astype(jnp.float64),
                         target_position_g=tgt_pos, target_velocity_g=tgt_vel)
    return new_state, out


def fill_braking(a_t, accel_available, g_from_site):
    """Thrust direction for a thrust magnitude fixed at ``accel_available`` (M-PD8 at the
    full-throttle position): the up and cross components (site axes, columns of
    ``g_from_site``) of the commanded a_T are kept and the downrange (braking) component is
    set to ±√(a² − a_up² − a_cross²) with its commanded sign, so the excess (or the shortfall)
    of the full-throttle thrust goes into braking, not into climbing. When the vertical and
    crossrange demand alone exceed the thrust, the command's own direction is kept. (The same
    rule as the flown law's AMAXHORIZ limit, lgc/descent_flown.py, applied both ways.)"""
    a_s = jnp.swapaxes(g_from_site, -1, -2) @ a_t
    room = accel_available ** 2 - a_s[..., 0] ** 2 - a_s[..., 1] ** 2
    down = jnp.where(a_s[..., 2] < 0.0, -1.0, 1.0) * jnp.sqrt(jnp.maximum(room, 0.0))
    filled = g_from_site @ jnp.stack([a_s[..., 0], a_s[..., 1], down], -1)
    return jnp.where(room > 0.0, filled, a_t)


def thrust_acceleration_between_cycles(state: GuidanceState, gravity_g, tau):
    """a_T at ``tau`` seconds after the last cycle in phases 1, 2: the linear law with the held
    C_i and T_GO running continuously, a_T = −g + C_odd + C_even (T_GO − τ) (M-PD1, M-PD3)."""
    return commanded_thrust_acceleration(state.coeffs, gravity_g, jnp.maximum(state.tgo_s - tau, 0.0))


# --- M-PD10: landing-site redesignation ------------------------------------------------------------

@pytree_dataclass
class Redesignation:
    """Result of a redesignation: ``site_g`` new site (G, now), ``hover_point_g`` h_HOV above it,
    ``los_g`` unit line of sight (the seed's direction cosines χ_X, χ_Y, χ_Z), ``los_distance_m``
    (the seed's d_LS), ``azimuth_change_rad`` (φ, the turn of the approach azimuth), ``valid``;
    the new phase-2 trajectory parameters (M-PD11, :func:`phase2_trajectory_parameters`):
    ``flight_path_angle_rad`` α_in, ``thrust_angle_rad`` λ_in, ``start_thrust_accel_g`` the
    redefined a_T(0) (G)."""

    site_g: jax.Array
    hover_point_g: jax.Array
    los_g: jax.Array
    los_distance_m: jax.Array
    azimuth_change_rad: jax.Array
    valid: jax.Array
    flight_path_angle_rad: jax.Array = dataclasses.field(default_factory=lambda: jnp.zeros(()))
    thrust_angle_rad: jax.Array = dataclasses.field(default_factory=lambda: jnp.zeros(()))
    start_thrust_accel_g: jax.Array = dataclasses.field(default_factory=lambda: jnp.zeros(3))


def phase2_trajectory_parameters(position_g, los_g, los_body, accel_magnitude):
    """The redesignation's NEW PHASE 2 TRAJECTORY PARAMETERS (M-PD11, seed ~1769–1781;
    reconstruction, docs/descent_derivation.md §7.1).

    The OCR reads α_in = γ_L − π/2 + 0.4 sin ε'_1 and λ_in = π − β_K + 0.4 sin ε'_1, "the flight
    path angle α_in and the thrust angle λ_in are used to redefine a_T(0)", followed by the
    direction cosines cos β_K, cos β_Y, cos β_Z. Read with the symbol table: β_X, β_Y, β_Z are
    the line of sight's direction cosines with the body axes (here ``los_body``, the output of
    :func:`window_line_of_sight_body`: cos β_Z = cos α_W, the OCR's "cos α_in" being the window
    angle α_W), γ_L the angle of the line of sight from the local vertical (up) at the LEM, and
    the flight-path / thrust angles the symbols χ* (flight path angle from the local horizon) and
    α* (thrust direction from the local horizon). So:

        α_in = γ_L − π/2        the depression of the sight line to the new site below the local
                                horizontal: the flight path of the new approach
        λ_in = π − β_X          the angle between the thrust axis (body +X) and the sight line
                                reversed (−χ): the thrust angle that keeps the site in the window

    The term 0.4 sin ε'_1 (ε' is in no symbol table) is unreadable and left out. a_T(0), the
    desired thrust acceleration at the start of the (new) visibility phase, is redefined with its
    magnitude ``accel_magnitude`` and its direction λ_in from −χ, turned in the vertical plane of
    the sight line toward the local vertical. (a_T(0) pre-determines the phase-1 end state
    (M-PD7); in phase 2 the linear law does not read it, so the redefinition changes no command.)
    Returns (α_in, λ_in, a_T(0) in G)."""
    up = _unit(position_g)
    chi = _unit(los_g)
    cos_g = jnp.clip(jnp.sum(chi * up, -1), -1.0, 1.0)
    alpha_in = jnp.arccos(cos_g) - 0.5 * jnp.pi
    lam = jnp.pi - jnp.arccos(jnp.clip(los_body[..., 0], -1.0, 1.0))
    back = -chi
    # unit vector ⟂ −χ in the vertical plane of χ, pointing up
    n = up - jnp.sum(up * back, -1, keepdims=True) * back
    n = _unit(n)
    a_dir = jnp.cos(lam)[..., None] * back + jnp.sin(lam)[..., None] * n
    return alpha_in, lam, jnp.asarray(accel_magnitude)[..., None] * a_dir


def window_line_of_sight_body(window_angle_rad, window_reference_elevation_rad=0.0):
    """Unit line of sight in body axes along the window centreline (M-PD10).

    The crew turns the LEM about its thrust axis until the new site lies on the window
    centreline, the body X–Z plane; the window angle α_W is read along that line, measured
    downward from the window reference (elevation e_W above +Z toward +X). So
    (cos β_X, cos β_Y, cos β_Z) = (−sin(α_W − e_W), 0, cos(α_W − e_W)).
    """
    a = window_angle_rad - window_reference_elevation_rad
    return jnp.stack([-jnp.sin(a), jnp.zeros_like(a), jnp.cos(a)], -1)


def designate_site(targets: DescentTargets, position_g, body_from_g, window_angle_rad, site_g):
    """New landing site from the window angle (M-PD10): the line of sight from the LEM meets the
    plane ``redesignation_plane_up_m`` above the present site (normal = site up):
    χ = body_from_gᵀ β (the seed's [cos χ] = (d_ij)ᵀ [cos β]); d_LS = ((P0 − r)·û)/(χ·û), the
    seed's d_LS = (X − X_D2)/cos χ_X in its platform form; new site = r + d_LS χ − plane_up û,
    optionally put on the sphere through the old site. φ = signed angle (about û) from the
    horizontal direction LEM → old site to LEM → new site."""
    up = _unit(site_g)
    los = jnp.swapaxes(body_from_g, -1, -2) @ window_line_of_sight_body(
        window_angle_rad, targets.window_reference_elevation_rad)
    plane_pt = site_g + targets.redesignation_plane_up_m * up
    den = jnp.sum(los * up, -1)
    d = jnp.sum((plane_pt - position_g) * up, -1) / jnp.where(den != 0.0, den, -1.0)
    valid = (den < 0.0) & (d > 0.0)
    p = position_g + d * los - targets.redesignation_plane_up_m * up
    r_site = safe_norm(site_g)
    p_sphere = _unit(p) * r_site
    new_site = jnp.where(targets.redesignation_project_to_sphere > 0.5, p_sphere, p)

    def horiz(x):
        return x - jnp.sum(x * up, -1, keepdims=True) * up

    a_old = horiz(site_g - position_g)
    a_new = horiz(new_site - position_g)
    phi = jnp.arctan2(jnp.sum(up * jnp.cross(a_old, a_new), -1), jnp.sum(a_old * a_new, -1))
    hover = new_site + targets.hover_altitude_m * _unit(new_site)
    los_b = window_line_of_sight_body(window_angle_rad, targets.window_reference_elevation_rad)
    alpha_in, lam_in, a_t0 = phase2_trajectory_parameters(
        position_g, los, los_b, safe_norm(targets.phase2_start_thrust_accel_mps2))
    return Redesignation(site_g=new_site, hover_point_g=hover, los_g=los, los_distance_m=d,
                         azimuth_change_rad=phi, valid=valid.astype(jnp.float64),
                         flight_path_angle_rad=alpha_in, thrust_angle_rad=lam_in, start_thrust_accel_g=a_t0)


def redesignate(targets: DescentTargets, state: GuidanceState, nav: NavInput, body_from_g,
                window_angle_rad, request=1.0):
    """Apply a crew redesignation (M-PD10) in phase 2: new site, approach azimuth turned by φ
    about the site's up (so the phase-2 end point and the hover velocities — given in site axes —
    turn with it: the seed's v'_Y2 = v_Y2 cos φ − v_Z2 sin φ, …), and new phase-2 C_i from the
    present state and T_GO (when T_GO ≥ (T_GO)min). ``request`` (0/1) is the crew's entry.
    Applied only when requested, enabled, in phase 2 and geometrically valid.
    Returns (state, Redesignation)."""
    site_now, g_from_site = site_at(state, state.t_s)
    res = designate_site(targets, nav.position_m, body_from_g, window_angle_rad, site_now)
    down_now = g_from_site[..., :, 2]
    up = _unit(site_now)
    down_new = rotate_by_rotation_vector(down_now, res.azimuth_change_rad * up)
    back = -state.omega_moon_g * state.t_s
    site_ep = rotate_by_rotation_vector(res.site_g, back)
    down_ep = rotate_by_rotation_vector(down_new, back)
    apply = ((request > 0.5) & (targets.redesignation_enabled > 0.5)
             & (state.phase == PHASE_VISIBILITY) & (res.valid > 0.5))
    st = replace(state, site_epoch_g=jnp.where(apply, site_ep, state.site_epoch_g),
                 downrange_epoch_g=jnp.where(apply, down_ep, state.downrange_epoch_g))
    tgo = st.tgo_s
    r_d, v_d = phase_target_g(targets.phase2, st, st.t_s + jnp.maximum(tgo, 0.0))
    c_new = guidance_coefficients(nav.position_m, nav.velocity_mps, r_d, v_d, tgo)
    upd = apply & (tgo >= targets.phase2.tgo_min_s)
    coeffs = tree_where(upd, c_new, st.coeffs)
    res = replace(res, valid=(apply).astype(jnp.float64))
    return replace(st, coeffs=coeffs), res
