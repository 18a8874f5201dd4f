"""The flown (1969) lunar descent guidance beside the seed's sheet-M law.

Apollo's P63 (braking) and P64 (approach) guidance: the target-referenced quadratic law of
Klumpp ("Apollo Lunar Descent Guidance", MIT CSDL R-695, 1971; Automatica 10, 1974) as Luminary
099 flies it (``LUNAR_LANDING_GUIDANCE_EQUATIONS.agc``, ``THROTTLE_CONTROL_ROUTINES.agc``), with
Apollo 11's pad-loaded targets. Sheet M's linear law (``lgc/descent.py``) stays the default; the
choice is the array leaf ``LgcParams.guidance_law`` (0 seed, 1 flown) and :func:`select_cycle`,
:func:`select_initialize` pick the branch with ``lax.cond`` (a select under ``vmap``), so both
laws fly over the same vehicle and can be compared. Everything here is pure, branch-free,
fixed-count and jit/vmap/jacfwd-safe. Derivations: ``docs/descent_derivation.md`` §9; equation
ids ``FL-n`` in ``docs/equations.md``.

Guidance frame (FL-1). Site-centred and turning with the Moon: origin at the landing site
``LAND`` (which the Moon carries round, ``descent.site_at``), axes (up, cross, down) with
up = LAND/|LAND| and down the horizontal part of ``LAND − r − k (t/4) v_rel`` (t the positive
time to go, v_rel = v − ω × r the surface-relative velocity, k = GAINBRAK / GAINAPPR). With
k = 1 the crossrange jerk of the commanded profile is zero (derivation §9.3). The frame is
recomputed each pass from the pass's time to go and held once t ≤ TCGF (the last 30 s of a
phase); position and velocity in it are r_g = Fᵀ (r − LAND), v_g = Fᵀ v_rel. The frame's
rotation terms (Coriolis, centrifugal: ≲ 0.01 m/s²) are neglected, as Luminary neglects them.

The law (FL-2). Over the time τ relative to the target (τ = −t now), the commanded net
acceleration is the quadratic a(τ) = A_T + B τ + C τ² that meets the target's position,
velocity and acceleration (R_T, V_T, A_T) at τ = 0 from the present (r_g, v_g). At τ = −t it is
Luminary's published A_CG = A_T − 6 (V_T + v_g)/t + 12 (R_T − r_g)/t². With the lead time L
(−LEADTIME, the engine and cycle lag) it is evaluated L later, at τ = −(t − L).

Time to go (FL-3). t is the root of the downrange (z) cubic that makes the profile's jerk at the
target B_z equal the target jerk J_T (§9.3): −J t³ + 6 A t² − (18 V_T + 6 v) t + 24 (R_T − r) = 0
(z components), by Newton from the last pass's t − Δt (TTFINCR), a fixed count of iterations.

Phases: 1 braking (P63) until t < TENDBRAK, then 2 approach (P64), its first guess t + |DELTTFAP|;
P64 until t < TENDAPPR, then the hover and vertical descent of ``descent.py`` (phases 3, 4, the
stand-in for P65/P66) to touchdown (5). Ignition (FL-5): the first ZOOMTIME seconds at the
minimum throttle (trim), attitude held; then full throttle. Throttle (FL-4): at the full-throttle
position until the commanded thrust falls to LOWCRIT, back to it only above HIGHCRIT
(``THROTTLE_CONTROL_ROUTINES``: one throttle recovery); at full throttle the thrust direction
keeps the vertical and crossrange demand and gives up braking (AMAXHORIZ).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from lemsim.lgc import descent as dg
from lemsim.numerics import event_select, safe_norm
from lemsim.pytree import pytree_dataclass, replace, static_field, tree_where
from lemsim.world import moon

LAW_SEED = 0.0
LAW_FLOWN = 1.0

TTF_MIN_S = 1.0e-3       # the time to go is kept above this (no division by zero)
TTF_MAX_S = 5_000.0

# Luminary 099 throttle scaling: FEXTRA = 4096 pulses = 5.13309020e4 N (THROTTLE_CONTROL_ROUTINES)
NEWTON_PER_THROTTLE_PULSE = 5.13309020e4 / 4096.0


def _f(x):
    return jnp.asarray(x, dtype=jnp.float64)


# --- pad loads ------------------------------------------------------------------------------------

@pytree_dataclass
class TargetSet:
    """One phase's pad-loaded targets (guidance frame up, cross, down; SI).

    ``position_m`` R_T (RBRFG / RAPFG, relative to the site), ``velocity_mps`` V_T (VBRFG /
    VAPFG, relative to the surface), ``acceleration_mps2`` A_T (ABRFG / AAPFG), ``jerk_down_mps3``
    the downrange target jerk J_T (JBRFG* / JAPFG* over 8, docs §9.5), ``t_end_s`` the time to
    go that ends the phase (TENDBRAK / TENDAPPR), ``frame_gain`` k of the frame's lead
    (GAINBRAK / GAINAPPR), ``frame_hold_s`` the time to go below which the frame is held
    (TCGFBRAK / TCGFAPPR).
    """

    position_m: jax.Array
    velocity_mps: jax.Array
    acceleration_mps2: jax.Array
    jerk_down_mps3: jax.Array
    t_end_s: jax.Array
    frame_gain: jax.Array
    frame_hold_s: jax.Array


@pytree_dataclass
class FlownPadLoad:
    """The flown law's erasable load (Apollo 11 values by default, :func:`apollo11_pad_load`).

    ``braking``, ``approach`` target sets; ``approach_ttf_increment_s`` −DELTTFAP (added to the
    time to go at the P63 → P64 switch as the first guess of the new cubic); ``lead_time_s``
    −LEADTIME; ``zoom_time_s`` ZOOMTIME (trim throttle after ignition); ``ttf_guess_s`` first
    guess of the time to go at ignition; ``throttle_low_n`` / ``throttle_high_n`` LOWCRIT /
    HIGHCRIT; ``thrust_max_n`` the thrust the AMAXHORIZ limit is taken against (the
    full-throttle thrust); ``n_newton_init`` / ``n_newton`` Newton iterations at ignition / per
    pass (static).
    """

    braking: TargetSet
    approach: TargetSet
    approach_ttf_increment_s: jax.Array
    lead_time_s: jax.Array
    zoom_time_s: jax.Array
    ttf_guess_s: jax.Array
    throttle_low_n: jax.Array
    throttle_high_n: jax.Array
    thrust_max_n: jax.Array
    n_newton_init: int = static_field(default=40)
    n_newton: int = static_field(default=8)


@pytree_dataclass
class FlownTargets:
    """What the flown cycle reads: the pad load and the shared sheet-M data (``descent``: the
    hover / vertical-descent targets of phases 3, 4 and the DPS throttle bands)."""

    pad: FlownPadLoad
    descent: dg.DescentTargets


# Apollo 11 pad load: Grumman LM Data Book, "LGC Prelaunch Erasable Load (Luminary 99)",
# SNA-8-D-027(II), amended 11 June 1969 (ibiblio.org/apollo/Documents/Luminary99PadLoads.pdf),
# words as stored (metres, centiseconds) converted to SI here: m/cs → ×100, m/cs² → ×10⁴,
# m/cs³ → ×10⁶, cs → /100. Guidance-frame components (up, cross, down).
A11_RBRFG_M = (52.375308, 0.0, -3254.836061)
A11_VBRFG_M_PER_CS = (-0.322710048, 0.0, -0.00316992)
A11_ABRFG_M_PER_CS2 = (1.9022568e-05, 0.0, -0.000277502112)
A11_JBRFG_STAR_M_PER_CS3 = -5.738399496e-09
A11_RAPFG_M = (33.858708, 0.0, -8.1668112)
A11_VAPFG_M_PER_CS = (-0.015218664, 0.0, 0.000755904)
A11_AAPFG_M_PER_CS2 = (-7.997952e-06, 0.0, -1.560576e-05)
A11_JAPFG_STAR_M_PER_CS3 = 5.50993056e-10
A11_GAINBRAK, A11_GAINAPPR = 1.0, 0.0
A11_TCGFBRAK_CS, A11_TCGFAPPR_CS = 3000.0, 3000.0
A11_TENDBRAK_CS, A11_TENDAPPR_CS = 6200.0, 1200.0
A11_DELTTFAP_CS, A11_LEADTIME_CS, A11_ZOOMTIME_CS = -11000.0, -220.0, 2600.0
A11_LOWCRIT_PULSES, A11_HIGHCRIT_PULSES = 2124.4, 2348.0
A11_RIGNX_M, A11_RIGNZ_M, A11_VIGN_M_PER_CS = -39782.453328, -436655.657, 16.90256208


def apollo11_pad_load(ttf_guess_s: float = 600.0) -> FlownPadLoad:
    """Apollo 11's targets in SI (module constants ``A11_*``; sources in ``docs/descent_derivation.md``
    §9.5). The starred jerk words hold 8 J_T (the TTF/8 form of the cubic, docs §9.5).
    ``ttf_guess_s`` (a chosen value) starts the first Newton solve; any guess above the braking
    root and below the cubic's far root (≈ 20,000 s) gives the same root."""
    vec = lambda x, k: _f([c * k for c in x])  # noqa: E731
    braking = TargetSet(
        position_m=vec(A11_RBRFG_M, 1.0), velocity_mps=vec(A11_VBRFG_M_PER_CS, 1e2),
        acceleration_mps2=vec(A11_ABRFG_M_PER_CS2, 1e4),
        jerk_down_mps3=_f(A11_JBRFG_STAR_M_PER_CS3 * 1e6 / 8.0), t_end_s=_f(A11_TENDBRAK_CS / 100.0),
        frame_gain=_f(A11_GAINBRAK), frame_hold_s=_f(A11_TCGFBRAK_CS / 100.0))
    approach = TargetSet(
        position_m=vec(A11_RAPFG_M, 1.0), velocity_mps=vec(A11_VAPFG_M_PER_CS, 1e2),
        acceleration_mps2=vec(A11_AAPFG_M_PER_CS2, 1e4),
        jerk_down_mps3=_f(A11_JAPFG_STAR_M_PER_CS3 * 1e6 / 8.0), t_end_s=_f(A11_TENDAPPR_CS / 100.0),
        frame_gain=_f(A11_GAINAPPR), frame_hold_s=_f(A11_TCGFAPPR_CS / 100.0))
    return FlownPadLoad(
        braking=braking, approach=approach,
        approach_ttf_increment_s=_f(-A11_DELTTFAP_CS / 100.0), lead_time_s=_f(-A11_LEADTIME_CS / 100.0),
        zoom_time_s=_f(A11_ZOOMTIME_CS / 100.0), ttf_guess_s=_f(ttf_guess_s),
        throttle_low_n=_f(A11_LOWCRIT_PULSES * NEWTON_PER_THROTTLE_PULSE),
        throttle_high_n=_f(A11_HIGHCRIT_PULSES * NEWTON_PER_THROTTLE_PULSE),
        thrust_max_n=_f(dg.DPS_FTP_THRUST_N))


def ignition_range_deg(site_radius_m: float = moon.RADIUS_M, landing_time_s: float = 710.0,
                       omega_moon_radps: float = 2.6617e-6, site_latitude_deg: float = 0.6833) -> float:
    """Central angle (deg) from PDI to the site at ``landing_time_s`` after PDI, from the ignition
    targets (docs §9.6): the throttle-up point RIGN (RIGNX up, RIGNZ downrange of the site at that
    time) is atan2(−RIGNZ, R_s + RIGNX) uprange; PDI is ZOOMTIME earlier at VIGN (the trim thrust
    changes the speed by < 0.5 %); meanwhile the Moon turns the westward approach's site toward
    the LEM by ω (t_land − ZOOMTIME) cos(latitude)."""
    x = site_radius_m + A11_RIGNX_M
    up_angle = math.atan2(-A11_RIGNZ_M, x)
    r_ign = math.hypot(x, A11_RIGNZ_M)
    zoom = A11_ZOOMTIME_CS / 100.0
    zoom_angle = A11_VIGN_M_PER_CS * 100.0 * zoom / r_ign
    turn = omega_moon_radps * (landing_time_s - zoom) * math.cos(math.radians(site_latitude_deg))
    return math.degrees(up_angle + zoom_angle - turn)


# --- FL-1: guidance frame ---------------------------------------------------------------------------

def surface_velocity(position_g, velocity_g, omega_g):
    """v_rel = v − ω × r (Luminary's ANGTERM): velocity relative to the turning Moon."""
    return velocity_g - jnp.cross(omega_g, position_g)


def guidance_frame(site_g, position_g, v_rel_g, ttf_s, gain):
    """Frame F (columns up, cross, down in G) of FL-1: up = site/|site|; down = horizontal part of
    site − r − k (t/4) v_rel; cross = down × up (``descent.site_axes``)."""
    aim = site_g - position_g - jnp.asarray(gain * ttf_s / 4.0)[..., None] * v_rel_g
    return dg.site_axes(site_g, aim)


def to_guidance(frame_g, site_g, position_g, v_rel_g):
    """(r_g, v_g) = (Fᵀ (r − site), Fᵀ v_rel)."""
    ft = jnp.swapaxes(frame_g, -1, -2)
    return ft @ (position_g - site_g), ft @ v_rel_g


# --- FL-2: the quadratic law ------------------------------------------------------------------------

def profile_coefficients(r_g, v_g, target: TargetSet, ttf_s):
    """(B, C) of the quadratic a(τ) = A_T + B τ + C τ² (τ relative to the target, now τ = T = −t)
    that reaches (R_T, V_T, A_T) at τ = 0 from (r_g, v_g) (derivation §9.2):
    B T³ = 24 (r − R_T) − 6 v T − 18 V_T T − 6 A_T T², C T³ = 3 (v − V_T − A_T T − B T²/2)."""
    t = jnp.maximum(ttf_s, TTF_MIN_S)[..., None]
    T = -t
    rt, vt, at = target.position_m, target.velocity_mps, target.acceleration_mps2
    b = (24.0 * (r_g - rt) - 6.0 * v_g * T - 18.0 * vt * T - 6.0 * at * T ** 2) / T ** 3
    c = 3.0 * (v_g - vt - at * T - 0.5 * b * T ** 2) / T ** 3
    return b, c


def acceleration_command(r_g, v_g, target: TargetSet, ttf_s, lead_s=0.0):
    """A_CG (guidance frame): the quadratic profile evaluated ``lead_s`` after now,
    at τ = −max(t − L, 0) (QUADGUID's lag-diminished time to go). With L = 0 this is
    A_T − 6 (V_T + v_g)/t + 12 (R_T − r_g)/t² (FL-2)."""
    b, c = profile_coefficients(r_g, v_g, target, ttf_s)
    tau = -jnp.maximum(jnp.maximum(ttf_s, TTF_MIN_S) - lead_s, 0.0)[..., None]
    return target.acceleration_mps2 + b * tau + c * tau ** 2


def limit_braking(afc_g, accel_max):
    """AMAXHORIZ: the thrust acceleration's braking (−down) component limited to
    √(a_max² − a_up² − a_cross²) (≥ 0), so the vertical and crossrange demand is kept."""
    room = accel_max ** 2 - afc_g[..., 0] ** 2 - afc_g[..., 1] ** 2
    lim = jnp.sqrt(jnp.maximum(room, 0.0))
    down = jnp.maximum(afc_g[..., 2], -lim)
    return jnp.concatenate([afc_g[..., :2], down[..., None]], -1)


# --- FL-3: time to go -------------------------------------------------------------------------------

def ttf_cubic(r_down, v_down, target: TargetSet):
    """Coefficients (c3, c2, c1, c0) of the time-to-go cubic in the positive time to go t (FL-3):
    −J t³ + 6 A t² − (18 V_T + 6 v) t + 24 (R_T − r) = 0, downrange components."""
    j = target.jerk_down_mps3
    return (-j, 6.0 * target.acceleration_mps2[..., 2],
            -(18.0 * target.velocity_mps[..., 2] + 6.0 * v_down),
            24.0 * (target.position_m[..., 2] - r_down))


def _cubic(c, t):
    return ((c[0] * t + c[1]) * t + c[2]) * t + c[3]


def _dcubic(c, t):
    return (3.0 * c[0] * t + 2.0 * c[1]) * t + c[2]


def solve_ttf(coeffs, guess_s, n: int, tol_s=1e-9):
    """Root of the cubic by ``n`` Newton steps from ``guess_s`` (kept in [TTF_MIN_S, TTF_MAX_S];
    a step is masked once |Δt| ≤ ``tol_s``). At convergence one Newton step with the slope held out
    of the derivative makes forward-mode derivatives the implicit-function ones
    (dt/dp = −(∂f/∂p)/(∂f/∂t)). Returns (t, converged 0/1)."""
    def body(_, carry):
        t, done = carry
        d = _dcubic(coeffs, t)
        step = _cubic(coeffs, t) / jnp.where(d != 0.0, d, 1.0)
        step = jnp.where((d != 0.0) & jnp.isfinite(step), step, 0.0)
        tn = jnp.clip(t - step, TTF_MIN_S, TTF_MAX_S)
        ndone = done | (jnp.abs(tn - t) <= tol_s)
        return jnp.where(done, t, tn), ndone

    t0 = jnp.clip(guess_s, TTF_MIN_S, TTF_MAX_S)
    t, _ = jax.lax.fori_loop(0, n, body, (t0, jnp.zeros_like(t0, dtype=bool)))
    t_sg = jax.lax.stop_gradient(t)
    f = _cubic(coeffs, t_sg)
    d = jax.lax.stop_gradient(_dcubic(coeffs, t_sg))
    scale = jnp.abs(coeffs[2]) * t_sg + jnp.abs(coeffs[3]) + 1.0
    converged = (jnp.abs(f) <= 1e-9 * scale) & (d != 0.0)
    t = jnp.where(d != 0.0, t_sg - f / jnp.where(d != 0.0, d, 1.0), t_sg)
    return t, converged.astype(jnp.float64)


# --- FL-4: throttle --------------------------------------------------------------------------------

def throttle_command(thrust_required_n, at_ftp, pad: FlownPadLoad, p: dg.ThrottleParams, thrust_required_prev_n=0.0):
    """Luminary's throttle logic with its hysteresis (FL-4). Returns (fraction, thrust N, at_ftp).

    Last command at the full-throttle position: stay there while the required thrust F is above
    LOWCRIT, else throttle to F. Last command throttleable: go to full throttle when F exceeds
    HIGHCRIT, else command F. Throttleable commands are clipped to [minimum, HIGHCRIT].
    ``thrust_required_prev_n`` (the last cycle's F) only gives the switch the derivative of its
    time (:func:`lemsim.numerics.event_select`); the values do not depend on it."""
    was_ftp = at_ftp > 0.5
    threshold = jnp.where(was_ftp, pad.throttle_low_n, pad.throttle_high_n)
    go_ftp = thrust_required_n > threshold
    frac = jnp.clip(thrust_required_n / p.rated_thrust_n, p.min_fraction,
                    pad.throttle_high_n / p.rated_thrust_n)
    throttle = event_select(go_ftp, go_ftp != was_ftp, p.ftp_fraction, frac,
                            thrust_required_n - threshold, thrust_required_prev_n - threshold)
    return throttle, throttle * p.rated_thrust_n, go_ftp.astype(jnp.float64)


# --- initialisation and the 2-s cycle --------------------------------------------------------------

def _phase_target(pad: FlownPadLoad, phase) -> TargetSet:
    return tree_where(phase >= dg.PHASE_VISIBILITY, pad.approach, pad.braking)


def _pass(pad: FlownPadLoad, target: TargetSet, frame_g, site_g, nav: dg.NavInput, omega_g, guess_s, n: int):
    """One guidance pass in a frame: TTF by Newton, A_CG, the thrust acceleration (G, before and
    after AMAXHORIZ) and the next frame. Returns (t, converged, a_t, a_t_limited, next_frame)."""
    v_rel = surface_velocity(nav.position_m, nav.velocity_mps, omega_g)
    r_g, v_g = to_guidance(frame_g, site_g, nav.position_m, v_rel)
    t, conv = solve_ttf(ttf_cubic(r_g[2], v_g[2], target), guess_s, n)
    acg = frame_g @ acceleration_command(r_g, v_g, target, t, pad.lead_time_s)
    a_t = acg - nav.gravity_mps2
    a_lim = frame_g @ limit_braking(jnp.swapaxes(frame_g, -1, -2) @ a_t, pad.thrust_max_n / nav.mass_kg)
    new_frame = guidance_frame(site_g, nav.position_m, v_rel, t, target.frame_gain)
    new_frame = jnp.where(t > target.frame_hold_s, new_frame, frame_g)
    return t, conv, a_t, a_lim, new_frame


def initialize_guidance(targets: FlownTargets, nav: dg.NavInput, site_epoch_g, downrange_epoch_g,
                        omega_moon_g, t_s=0.0) -> dg.GuidanceState:
    """P63 ignition: braking phase, the frame and the time to go solved together (three passes,
    as the ignition algorithm's ?GUIDSUB), the first thrust direction; the trim period starts."""
    pad = targets.pad
    z3 = jnp.zeros(3)
    st = dg.GuidanceState(
        phase=_f(dg.PHASE_BRAKING), t_s=_f(t_s), t_phase_s=_f(0.0), tgo0_s=_f(0.0),
        coeffs=dg.GuidanceCoefficients(z3, z3), attitude_cmd_rad=z3, at_ftp=_f(1.0),
        site_epoch_g=_f(site_epoch_g), downrange_epoch_g=_f(downrange_epoch_g),
        omega_moon_g=_f(omega_moon_g), tgo_converged=_f(0.0), t_start_s=_f(t_s))
    site, _ = dg.site_at(st, st.t_s)
    v_rel = surface_velocity(nav.position_m, nav.velocity_mps, st.omega_moon_g)
    br = pad.braking
    frame = guidance_frame(site, nav.position_m, v_rel, pad.ttf_guess_s, br.frame_gain)
    t = pad.ttf_guess_s
    for _ in range(3):
        t, conv, a_t, a_lim, frame = _pass(pad, br, frame, site, nav, st.omega_moon_g, t, pad.n_newton_init)
    return replace(st, tgo0_s=t, frame_g=frame, attitude_cmd_rad=dg.thrust_direction_angles(a_lim),
                   tgo_converged=conv)


def guidance_cycle(targets: FlownTargets, state: dg.GuidanceState, nav: dg.NavInput, dt):
    """One 2-s pass of the flown law (FL-1…5); same signature and output as ``descent.guidance_cycle``.

    1. Clock advances by dt; phase switches from the last pass's t: P63 → P64 when t < TENDBRAK
       (first guess t + |DELTTFAP|), P64 → hover (phase 3) when t < TENDAPPR, then sheet M's
       hover switches (3 → 4 at h_HOV, 4 → 5 at contact).
    2. Phases 1, 2: t by Newton from t − dt, A_CG with the lead, a_T = A_CG − g, AMAXHORIZ at the
       full-throttle thrust; the frame for the next pass. Phases 3, 4: ``descent``'s hover law.
    3. Throttle (FL-4) on the unlimited demand m |a_T|; thrust direction along the limited a_T.
       The first ZOOMTIME seconds: minimum throttle, attitude held (FL-5).
    """
    pad, dt_t = targets.pad, targets.descent
    t_clock = state.t_s + dt
    ttf_prev = state.tgo0_s
    to_appr = (state.phase == dg.PHASE_BRAKING) & (ttf_prev < pad.braking.t_end_s)
    to_hover = (state.phase == dg.PHASE_VISIBILITY) & (ttf_prev < pad.approach.t_end_s)
    phase = jnp.where(to_appr, dg.PHASE_VISIBILITY, jnp.where(to_hover, dg.PHASE_HOVER_APPROACH, state.phase))
    phase, _ = dg.phase_switch(dt_t, phase, jnp.inf, nav.altitude_m)
    guess = jnp.maximum(ttf_prev - dt + jnp.where(to_appr, pad.approach_ttf_increment_s, 0.0), 1.0)
    st = replace(state, phase=phase, t_s=t_clock, t_phase_s=_f(0.0))

    site_now, _ = dg.site_at(st, t_clock)
    target = _phase_target(pad, phase)
    t, conv, a_guid, a_lim, frame = _pass(pad, target, state.frame_g, site_now, nav, st.omega_moon_g,
                                          guess, pad.n_newton)
    powered = (phase == dg.PHASE_BRAKING) | (phase == dg.PHASE_VISIBILITY)
    hover = (phase == dg.PHASE_HOVER_APPROACH) | (phase == dg.PHASE_VERTICAL_DESCENT)
    engine_off = (phase == dg.PHASE_TOUCHDOWN) | (phase == dg.PHASE_INACTIVE)
    a_net_hover = dg.hover_to_touchdown_accel(dt_t, phase, nav.position_m, nav.velocity_mps, nav.altitude_m,
                                              nav.altitude_rate_mps, site_now, st.omega_moon_g)
    a_hover = dg.hover_thrust_acceleration(dt_t, a_net_hover, nav.gravity_mps2, site_now, nav.mass_kg)
    a_t = jnp.where(powered, a_guid, jnp.where(hover, a_hover, 0.0))
    a_dir = jnp.where(powered, a_lim, a_t)

    zoom = powered & (t_clock - state.t_start_s < pad.zoom_time_s)
    hold = zoom | engine_off
    att = jnp.where(hold, state.attitude_cmd_rad, dg.thrust_direction_angles(a_dir))
    f_req = nav.mass_kg * safe_norm(a_t)
    throttle, thrust, at_ftp = throttle_command(f_req, state.at_ftp, pad, dt_t.throttle, state.thrust_required_prev_n)
    at_ftp = jnp.where(zoom, 1.0, at_ftp)                    # FLATOUT at the end of the trim period
    throttle = jnp.where(zoom, dt_t.throttle.min_fraction, throttle)
    throttle = jnp.where(engine_off, 0.0, throttle)
    thrust = throttle * dt_t.throttle.rated_thrust_n

    r_tgt = site_now + frame @ target.position_m
    v_tgt = frame @ target.velocity_mps + jnp.cross(st.omega_moon_g, r_tgt)
    tgt_pos = jnp.where(powered, r_tgt, site_now)
    tgt_vel = jnp.where(powered, v_tgt, jnp.cross(st.omega_moon_g, site_now))
    new_state = replace(st, tgo0_s=jnp.where(powered, t, 0.0), frame_g=jnp.where(powered, frame, state.frame_g),
                        attitude_cmd_rad=att, at_ftp=at_ftp,
                        thrust_required_recent_n=dg.push_recent(state.thrust_required_recent_n, f_req),
                        tgo_converged=jnp.where(powered, conv, state.tgo_converged))
    out = dg.GuidanceOutput(phase=phase, tgo_s=jnp.where(powered, t, 0.0), thrust_accel_cmd_mps2=a_dir,
                            thrust_cmd_n=thrust, thrust_required_n=f_req, throttle=throttle,
                            attitude_cmd_rad=att, body_from_g_cmd=dg.body_from_guidance(att),
                            attitude_hold=hold.astype(jnp.float64), engine_off=engine_off.astype(jnp.float64),
                            target_position_g=tgt_pos, target_velocity_g=tgt_vel)
    return new_state, out


# --- the law choice -----------------------------------------------------------------------------------

def select_initialize(law, descent_targets: dg.DescentTargets, pad: FlownPadLoad, nav: dg.NavInput,
                      site_epoch_g, downrange_epoch_g, omega_moon_g, t_s=0.0) -> dg.GuidanceState:
    """``descent.initialize_guidance`` (law 0) or :func:`initialize_guidance` (law 1), by ``lax.cond``."""
    args = (nav, site_epoch_g, downrange_epoch_g, omega_moon_g, _f(t_s))
    seed = lambda a: replace(dg.initialize_guidance(descent_targets, *a), t_start_s=a[-1])  # noqa: E731
    flown = lambda a: initialize_guidance(FlownTargets(pad, descent_targets), *a)  # noqa: E731
    return jax.lax.cond(law > 0.5, flown, seed, args)


def select_cycle(law, descent_targets: dg.DescentTargets, pad: FlownPadLoad, state: dg.GuidanceState,
                 nav: dg.NavInput, dt):
    """``descent.guidance_cycle`` (law 0) or :func:`guidance_cycle` (law 1), by ``lax.cond``."""
    seed = lambda a: dg.guidance_cycle(descent_targets, *a)  # noqa: E731
    flown = lambda a: guidance_cycle(FlownTargets(pad, descent_targets), *a)  # noqa: E731
    return jax.lax.cond(law > 0.5, flown, seed, (state, nav, _f(dt)))

