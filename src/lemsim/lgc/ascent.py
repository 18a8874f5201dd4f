"""LGC powered-ascent guidance, pure functions — the seed's sheet N boxes N-41 … N-51 (seed ~2140–2328).

These are the pieces the ascent closed loop (a later session) strings together; each is a pure
function over arrays (float64, branch-free, fixed iteration counts), safe under jit, vmap and
jacfwd. The OCR of sheet 8 kept the box numbers 41 … 51 but garbled most formulas; the
reconstructions and their derivations are in ``docs/ascent_derivation.md`` §2, and every
function says which box it implements. Ids without a surviving number get project labels
N-PAn (as sheet M's M-PDn).

Rocket model. The APS burns at constant thrust F and mass flow ṁ, so the thrust acceleration is

    A_T(t) = V_e / (τ − t),        V_e = F/ṁ (exhaust velocity),  τ = m0/ṁ (time to burn up)

with t from the time origin of τ (τ is "the effective time constant that relates exhaust
velocity to initial acceleration", A_T(0) = V_e/τ). Below, τ is always referred to the present
instant (Luminary calls it TBUP), so A_T(now) = V_e/τ.

* (N-41) T_GO from the rocket equation by Newton–Raphson:
  F(T) = |V_G| + V_e ln(1 − T/τ) = 0, F'(T) = −V_e/(τ − T), T_{i+1} = T_i − F/F'.
* (N-48) velocity gained in T: ΔV(T) = −V_e ln(1 − T/τ).
* (N-49) distance travelled in zero g from now to T_GO:
  Δs = −V_e [(T_GO − τ) ln(1 − T_GO/τ) − T_GO] (legible in the OCR).
* (N-43) least-squares fit of V_e and τ from the PIPA increments: c_i = Δt/ΔV_i = 1/A_T is
  linear in t, c(t) = (τ0 − t)/V_e; a straight-line fit gives V_e = −1/slope.
* (N-44, N-45) the matrix b_ij from IMU (platform) axes to local vertical–local horizontal
  axes: x up (r̂), y downrange (n̂ × r̂, normalised), z = x × y (along the ascent-plane normal n̂).
* (N-46) the commanded acceleration back to IMU axes, a_IMU = b_ijᵀ a_LVLH.
* (N-50) the LVLH acceleration commands: a_x = g_eff + C1 + C2 T_GO (radial), a_z = C3 + C4 T_GO
  (normal to the ascent plane), a_y = +[A_T² − (a_x² + a_z²)]^½ (downrange takes the rest of the
  fixed APS thrust); C1…C4 are sheet M's linear-in-T_GO coefficients (M-PD2,
  :func:`lemsim.lgc.descent.guidance_coefficients`).
* (N-47, N-51) shutdown when T_GO ≤ T_E, T_E the tail-off compensation time: the cut-off
  signal goes out T_E early so that the thrust tail-off supplies the remaining velocity,
  T_E = ΔV_tail/A_T with ΔV_tail the tail-off velocity increment per unit mass (pre-loaded).
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from lemsim.lgc.ascent_prelaunch import PrelaunchParams, PrelaunchResult, empty_result
from lemsim.lgc.descent import DPS_FTP_THRUST_N, _unit, guidance_coefficients  # NaN-safe unit
from lemsim.numerics import dot3, matvec3, ordered_sum, safe_norm, value_with_derivative
from lemsim.pytree import pytree_dataclass, replace, tree_where

Array = jnp.ndarray

TGO_ITERATIONS = 12         # Newton passes for (N-41); from a warm start 2–3 suffice, from 0.99 τ 9
_TGO_TOL_S = 1e-10          # |ΔT_GO| at which a lane is converged


def _f64(x):
    return jnp.asarray(x, dtype=jnp.float64)


# --- rocket-equation pieces: N-41, N-48, N-49 -------------------------------------------------------

def rocket_delta_v(tgo_s, ve_mps, tau_s):
    """(N-48) velocity gained at constant thrust in ``tgo_s``: ΔV = −V_e ln(1 − T/τ) (m/s)."""
    return -ve_mps * jnp.log1p(-tgo_s / tau_s)


def zero_g_distance(tgo_s, ve_mps, tau_s):
    """(N-49) distance travelled in zero g from now to T_GO: Δs = −V_e[(T − τ) ln(1 − T/τ) − T] (m).

    It is ∫₀ᵀ ΔV(t) dt of (N-48); the seed's formula, legible in the OCR.
    """
    return -ve_mps * ((tgo_s - tau_s) * jnp.log1p(-tgo_s / tau_s) - tgo_s)


def tgo_rocket_equation(vg_mps, ve_mps, tau_s, tgo_guess_s, iterations: int = TGO_ITERATIONS):
    """(N-41) T_GO by Newton–Raphson on the rocket equation; returns (T_GO, converged 0/1).

    F(T) = |V_G| + V_e ln(1 − T/τ), F'(T) = −V_e/(τ − T), T_{i+1} = T_i − F(T_i)/F'(T_i),
    started from ``tgo_guess_s`` (at the end of the vertical rise the seed's (T_GO)_0, later the
    last cycle's T_GO less the cycle time). F is concave and decreasing, so from either side the
    iterates end on the root from above; a step past τ (no solution there) goes halfway to τ
    instead, and a guess outside [0, 0.99 τ] is clipped. Fixed passes, a convergence mask, and one
    closing step with the derivative held constant (exact implicit-function derivatives, as in
    ``descent.regula_falsi_tgo``). |V_G| ≥ 0 always has the root τ(1 − e^{−V_G/V_e}) < τ.
    """
    vg = _f64(vg_mps)
    ve = _f64(ve_mps)
    tau = _f64(tau_s)
    shape = jnp.broadcast_shapes(vg.shape, ve.shape, tau.shape, jnp.shape(tgo_guess_s))
    sg = lax.stop_gradient
    vg_s, ve_s, tau_s_ = sg(vg), sg(ve), sg(tau)
    t0 = jnp.broadcast_to(jnp.clip(sg(_f64(tgo_guess_s)), 0.0, 0.99 * tau_s_), shape)

    def body(_, carry):
        t, done = carry
        f = vg_s + ve_s * jnp.log1p(-t / tau_s_)
        fp = -ve_s / (tau_s_ - t)
        trial = t - f / fp
        trial = jnp.where(trial >= tau_s_, 0.5 * (t + tau_s_), jnp.maximum(trial, 0.0))
        conv = jnp.abs(trial - t) <= _TGO_TOL_S
        t = jnp.where(done, t, trial)
        return t, done | conv

    t, done = lax.fori_loop(0, iterations, body, (t0, jnp.zeros(shape, bool)))
    t = sg(t)
    f = vg + ve * jnp.log1p(-t / tau)
    fp = sg(-ve_s / (tau_s_ - t))
    return t - f / fp, done.astype(jnp.float64)


def tgo_closed_form(vg_mps, ve_mps, tau_s):
    """The root of (N-41) for constant V_G: T_GO = τ (1 − e^{−V_G/V_e}) (a check, and a warm start)."""
    return -tau_s * jnp.expm1(-vg_mps / ve_mps)


# --- N-43: least-squares fit of V_e and τ --------------------------------------------------------------

@pytree_dataclass
class RocketFit:
    """Result of :func:`fit_exhaust_velocity_and_tau`."""

    ve_mps: Array         # V_e
    tau_s: Array          # τ referred to ``t_now_s``
    thrust_accel_mps2: Array   # A_T(now) = V_e/τ
    ok: Array             # 1 when the fit is well posed (≥ 2 distinct samples, slope < 0)


def _osum(x, axis=-1):
    return ordered_sum(x, axis)            # a fixed order of adds: a vmapped batch rounds as one run


def _line_fit(t, c, w):
    sw = _osum(w, -1)
    sw_s = jnp.where(sw > 0.0, sw, 1.0)
    tm = _osum(w * t, -1) / sw_s
    cm = _osum(w * c, -1) / sw_s
    dtm = t - tm[..., None]
    stt = _osum(w * dtm * dtm, -1)
    stc = _osum(w * dtm * (c - cm[..., None]), -1)
    ok = (sw >= 2.0) & (stt > 0.0)
    beta = stc / jnp.where(ok, stt, 1.0)
    ok = ok & (beta < 0.0)
    return tm, cm, jnp.where(ok, beta, -1.0), ok


def fit_exhaust_velocity_and_tau(t_mid_s, dt_s, dv_mps, weight, t_now_s, passes: int = 2):
    """(N-43) least-squares fit of V_e and τ from PIPA velocity increments.

    Samples i (fixed-size arrays, the last axis; ``weight`` 1 for a sample in the summation
    interval, 0 for an empty slot): ΔV_i sensed over the computational interval Δt_i centred on
    t_i. The sheet's quotient c_i = Δt_i/ΔV_i is the reciprocal thrust acceleration, which for
    the rocket is a straight line in time, c(t) = (τ0 − t)/V_e. The ordinary least-squares line
    c = α + β t through the samples (the sheet's sums over the interval t … t + Δt) gives

        V_e = −1/β,      τ(now) = V_e c(t_now) = −(α + β t_now)/β.

    Pass 1 is the seed's fit. Δt/ΔV is the reciprocal of the *mean* acceleration over the
    interval, which differs from 1/A_T at mid-interval by the factor
    (ΔV/2V_e)/tanh(ΔV/2V_e) ≈ 1 + (ΔV/V_e)²/12 (exact for the rocket: ΔV = 2V_e atanh(Δt/2(τ − t))),
    a bias of ~1e-6 for 2 s samples. ``passes`` = 2 (default) refits once with c_i scaled by
    that factor at the pass-1 V_e, which removes it; ``passes`` = 1 is the seed's fit alone.
    Times are centred on their weighted mean before the sums, so the fit is well conditioned
    whatever the clock's origin. Increments of quantised PIPA counts (1 cm/s) are used as they
    come; the noise averages in the sums.
    """
    t = _f64(t_mid_s)
    dt = _f64(dt_s)
    dv = _f64(dv_mps)
    pos = dv > 0.0
    w = _f64(weight) * pos
    dv_s = jnp.where(pos, dv, 1.0)
    c = dt / dv_s
    tm, cm, beta, ok = _line_fit(t, c, w)
    for _ in range(passes - 1):
        q = dv_s * (-beta[..., None]) / 2.0                      # ΔV/2V_e at the last V_e
        c_mid = c * q / jnp.tanh(jnp.where(q > 0.0, q, 1.0))
        tm, cm, beta, ok2 = _line_fit(t, c_mid, w)
        ok = ok & ok2
    c_now = cm + beta * (_f64(t_now_s) - tm)
    ve = -1.0 / beta
    tau = ve * c_now
    ok = ok & (tau > 0.0)                   # a τ ≤ 0 (past the fitted burn-out) is no fit
    tau_s = jnp.where(ok, tau, 1.0)
    return RocketFit(ve_mps=jnp.where(ok, ve, 0.0), tau_s=jnp.where(ok, tau, 0.0),
                     thrust_accel_mps2=jnp.where(ok, ve / tau_s, 0.0), ok=ok.astype(jnp.float64))


# --- N-44 … N-46: LVLH matrix and the command in IMU axes ---------------------------------------------

def lvlh_from_platform(position, plane_normal):
    """(N-44, N-45) b_ij: rows are the LVLH axes in IMU (platform) components.

    x = r̂ (local vertical, up), y = unit(n̂ × r̂) (local horizontal, downrange in the ascent
    plane whose normal is n̂), z = x × y (horizontal, along n̂'s part normal to r̂). The OCR shows
    the rows as the position direction, the cross-product row and the plane normal; this is that
    matrix made exactly orthonormal when the LEM is off the plane.
    """
    x = _unit(_f64(position))
    y = _unit(jnp.cross(_f64(plane_normal), x))
    z = jnp.cross(x, y)
    return jnp.stack([x, y, z], -2)


def lvlh_to_platform(b_ij, accel_lvlh):
    """(N-46) a_IMU = b_ijᵀ (a_x, a_y, a_z)."""
    return matvec3(jnp.swapaxes(b_ij, -1, -2), accel_lvlh)       # elementwise: batch-stable


def effective_gravity(position, velocity, mu):
    """g_eff = μ/r² − v_h²/r: gravity less the centrifugal term, along −r̂ (N-50's radial axis).

    The radial equation of motion is r̈ = a_Tx − μ/r² + v_h²/r, so a thrust radial acceleration
    a_Tx = g_eff + C1 + C2 T_GO makes r̈ follow the linear law (as sheet M's M-PD1 compensates
    gravity, and as Luminary's GEFF does).
    """
    r = safe_norm(_f64(position))
    r = jnp.where(r > 0.0, r, 1.0)
    rdot = jnp.sum(position * velocity, -1) / r
    v2 = jnp.sum(velocity * velocity, -1)
    vh2 = jnp.maximum(v2 - rdot * rdot, 0.0)
    return mu / (r * r) - vh2 / r


def lvlh_acceleration_command(radial_m, radial_rate_mps, target_radial_m, target_radial_rate_mps,
                              out_of_plane_m, out_of_plane_rate_mps, g_eff_mps2, thrust_accel_mps2,
                              tgo_s):
    """(N-50) LVLH thrust-acceleration command (a_x, a_y, a_z) and the coefficients (C1…C4).

    Radial (x) and out-of-plane (z) are the constrained axes: r → r_D, ṙ → ṙ_D and
    Y*_D = 0, Ẏ*_D = 0 at T_GO, with sheet M's coefficients (M-PD2) C_odd = 4Δv/T − 6Δr/T²,
    C_even = 12Δr/T³ − 6Δv/T²:

        a_x = g_eff + C1 + C2 T_GO,   a_z = C3 + C4 T_GO,   a_y = +[A_T² − (a_x² + a_z²)]^½.

    Downrange takes what the fixed APS thrust A_T leaves. When a_x² + a_z² exceeds A_T² the
    constrained pair is scaled to A_T and a_y = 0 (the sheet gives no rule; this keeps the
    magnitude the engine delivers). Returns (a (…, 3), c_const (…, 2), c_tgo (…, 2)).
    """
    pos = jnp.stack([_f64(radial_m), _f64(out_of_plane_m)], -1)
    vel = jnp.stack([_f64(radial_rate_mps), _f64(out_of_plane_rate_mps)], -1)
    tpos = jnp.stack([_f64(target_radial_m), jnp.zeros_like(_f64(target_radial_m))], -1)
    tvel = jnp.stack([_f64(target_radial_rate_mps), jnp.zeros_like(_f64(target_radial_rate_mps))], -1)
    coeffs = guidance_coefficients(pos, vel, tpos, tvel, _f64(tgo_s))
    net = coeffs.c_const + coeffs.c_tgo * _f64(tgo_s)[..., None]
    ax = g_eff_mps2 + net[..., 0]
    az = net[..., 1]
    at = _f64(thrust_accel_mps2)
    a2 = ax * ax + az * az
    over = a2 > at * at
    scale = jnp.where(over, at / jnp.sqrt(jnp.where(over, a2, 1.0)), 1.0)
    ax, az = ax * scale, az * scale
    ay = jnp.sqrt(jnp.maximum(at * at - (ax * ax + az * az), 0.0))
    return jnp.stack([ax, ay, az], -1), coeffs.c_const, coeffs.c_tgo


# --- N-47, N-51: shutdown with tail-off compensation ----------------------------------------------------

def tail_off_time(tail_off_dv_mps, thrust_accel_mps2):
    """T_E = ΔV_tail / A_T: the time early the cut-off signal must go (N-47, N-51; symbol T_E).

    ΔV_tail is the velocity the APS adds after the cut-off signal (its tail-off impulse over the
    vehicle mass; a pre-loaded constant, as Luminary's pad-loaded ATDECAY); at the present
    thrust acceleration A_T it is worth T_E seconds of full thrust.
    """
    at = _f64(thrust_accel_mps2)
    return jnp.where(at > 0.0, _f64(tail_off_dv_mps) / jnp.where(at > 0.0, at, 1.0), 0.0)


def shutdown(tgo_s, tail_off_s):
    """(N-47, N-51) engine-off signal: 1 when T_GO ≤ T_E."""
    return (_f64(tgo_s) <= _f64(tail_off_s)).astype(jnp.float64)


# --- N-42: free-flight time -----------------------------------------------------------------------------

def free_flight_time(intercept_time_s, time_since_liftoff_s, tgo_s):
    """(N-42) t_ff = T_I − (t + T_GO): from the predicted burnout to the fixed intercept time."""
    return _f64(intercept_time_s) - (_f64(time_since_liftoff_s) + _f64(tgo_s))


def velocity_to_be_gained(required_velocity, velocity, mean_gravity, tgo_s):
    """(N-PA2) V_G = V_req − (V + ḡ T_GO): burnout velocity required less the velocity the
    vehicle will have at burnout from its present velocity and gravity alone (ḡ the average
    gravity over the remaining burn)."""
    return _f64(required_velocity) - (_f64(velocity) + _f64(mean_gravity) * _f64(tgo_s)[..., None])


# --- the powered-ascent cycle (closed loop): N-41 … N-51 strung together --------------------------------

#: ascent phases (``AscentState.phase``, telemetry ``lgc.ascent_phase``)
ASC_INACTIVE, ASC_VERTICAL_RISE, ASC_STEERING, ASC_TGO_HOLD, ASC_CUTOFF = 0.0, 1.0, 2.0, 3.0, 4.0
#: engine codes (``AscentState.engine``)
ENGINE_NONE, ENGINE_APS, ENGINE_DPS = 0.0, 1.0, 2.0
#: target modes (``AscentParams.mode``)
MODE_INSERTION, MODE_INTERCEPT = 0.0, 1.0

FIT_SLOTS = 30              # N-43 window: 30 LGC cycles (60 s) of PIPA increments


@pytree_dataclass
class AscentParams:
    """The ascent program's pad loads (array leaves).

    ``mode`` 0: (b) insertion targets — burnout altitude ``target_altitude_m`` above the LGC's
    site radius (h_BO), radial rate ``target_radial_rate_mps`` (ṙ_D) and horizontal speed
    ``target_horizontal_speed_mps`` (inertial), in the plane of normal ``plane_normal_m``;
    1: (a) the seed's direct ascent to intercept — the burnout velocity from Lambert (N-30) to
    the CSM at ``intercept_time_s`` (T_I, from the epoch), the CSM's position there from the
    LGC's CSM state vector (``csm_position_m``, ``csm_velocity_mps`` at ``csm_epoch_s``, Kepler),
    burnout at the same designated altitude. ``ignition_time_s`` the lift-off (program 2; inf:
    none), ``vertical_rise_s`` the vertical rise (Apollo 11: about 10 s), ``tgo_min_s`` the
    (T_GO)min below which the attitude is held and only T_GO and the cut-off are computed.
    Engine pad loads: ``aps_thrust_n`` and ``aps_exhaust_velocity_mps`` the APS thrust and
    exhaust velocity, ``dps_thrust_n`` and ``dps_exhaust_velocity_mps`` the DPS's at the FTP (an
    ABORT on the DPS), ``aps_tail_off_impulse_ns`` and ``dps_tail_off_impulse_ns`` the tail-off
    impulses (N·s) behind ΔV_tail = I/m (N-47, N-51). ``use_fit`` 1: V_e
    and τ from the N-43 fit once ``fit_min_samples`` cycles are in, else (and before) the
    pre-loaded values (τ = V_e m/F from the LGC's mass). ``prelaunch`` the pre-launch
    computations' pad loads (``lgc/ascent_prelaunch.py``: with its window on, the lift-off time
    and T_I come from the direct launch window instead of ``ignition_time_s`` and
    ``intercept_time_s``).
    """

    mode: Array
    ignition_time_s: Array
    vertical_rise_s: Array
    target_altitude_m: Array
    target_radial_rate_mps: Array
    target_horizontal_speed_mps: Array
    plane_normal_m: Array
    intercept_time_s: Array
    csm_position_m: Array
    csm_velocity_mps: Array
    csm_epoch_s: Array
    tgo_min_s: Array
    aps_thrust_n: Array
    aps_exhaust_velocity_mps: Array
    aps_tail_off_impulse_ns: Array
    dps_thrust_n: Array
    dps_exhaust_velocity_mps: Array
    dps_tail_off_impulse_ns: Array
    use_fit: Array
    fit_min_samples: Array
    prelaunch: PrelaunchParams

    @classmethod
    def default(cls) -> "AscentParams":
        from lemsim.units import FT, LBF
        f = _f64
        aps_f = 3_500.0 * LBF
        dps_f = DPS_FTP_THRUST_N          # FMAX [LGC]: the FTP the abort on the DPS commands
        # Apollo 11 P12 injection targets (../shared/REFERENCES.md: 5,509.5 ft/s horizontal,
        # +19.5 ft/s radial; burnout altitude 60,000 ft)
        return cls(mode=f(MODE_INSERTION), ignition_time_s=f(jnp.inf), vertical_rise_s=f(10.0),
                   target_altitude_m=f(60_000.0 * FT), target_radial_rate_mps=f(19.5 * FT),
                   target_horizontal_speed_mps=f(5_509.5 * FT), plane_normal_m=f([0.0, 0.0, 1.0]),
                   intercept_time_s=f(jnp.inf), csm_position_m=f([1.85e6, 0.0, 0.0]),
                   csm_velocity_mps=f([0.0, 1630.0, 0.0]), csm_epoch_s=f(0.0), tgo_min_s=f(4.0),
                   aps_thrust_n=f(aps_f), aps_exhaust_velocity_mps=f(3030.0),
                   aps_tail_off_impulse_ns=f(aps_f * 0.2), dps_thrust_n=f(dps_f),
                   dps_exhaust_velocity_mps=f(2955.9), dps_tail_off_impulse_ns=f(dps_f * 0.2),
                   use_fit=f(1.0), fit_min_samples=f(20.0), prelaunch=PrelaunchParams.default())


@pytree_dataclass
class AscentState:
    """The ascent program's erasable: phase, engine, clocks, the last cycle's T_GO, V̄_G and
    command, the designated burnout point, the cut-off time, and the N-43 window."""

    phase: Array
    engine: Array
    ignition_time_s: Array
    rise_end_s: Array
    tgo_s: Array
    vg_mps: Array              # (3,) V̄_G, M axes
    u_cmd: Array               # (3,) commanded thrust direction, M axes
    burnout_m: Array           # (3,) designated burnout position r_BO
    required_velocity_mps: Array  # (3,) V_req at burnout
    cutoff_time_s: Array       # engine-off signal time (inf: not yet scheduled)
    tail_off_s: Array          # T_E of the last cycle
    ve_mps: Array              # V_e used (fit or pre-loaded)
    tau_s: Array               # τ used
    fit_ok: Array
    fit_t_s: Array             # (FIT_SLOTS,) sample mid-times
    fit_dv_mps: Array          # (FIT_SLOTS,) sensed |ΔV| per cycle
    fit_w: Array               # (FIT_SLOTS,) 1: slot filled
    fit_count: Array
    csm_at_intercept_m: Array  # (3,) the LGC's CSM at T_I (mode (a))
    lambert_valid: Array
    planned_liftoff_s: Array   # program 2's lift-off time from the pre-launch window (NaN: the pad load)
    planned_intercept_s: Array  # T_I in force: the pre-launch window's (NaN before: the pad load)
    prelaunch: PrelaunchResult  # the pre-launch computations' results (NaN: none made)


def ascent_initial(u_up=(1.0, 0.0, 0.0)) -> AscentState:
    z = _f64(0.0)
    z3 = jnp.zeros(3)
    zs = jnp.zeros(FIT_SLOTS)
    return AscentState(phase=z, engine=z, ignition_time_s=_f64(jnp.nan), rise_end_s=z, tgo_s=z, vg_mps=z3,
                       u_cmd=_f64(u_up), burnout_m=z3, required_velocity_mps=z3, cutoff_time_s=_f64(jnp.inf),
                       tail_off_s=z, ve_mps=z, tau_s=z, fit_ok=z, fit_t_s=zs, fit_dv_mps=zs, fit_w=zs,
                       fit_count=z, csm_at_intercept_m=z3, lambert_valid=z, planned_liftoff_s=_f64(jnp.nan),
                       planned_intercept_s=_f64(jnp.nan), prelaunch=empty_result())


def ascent_start(p: AscentParams, st: AscentState, t_s, engine, vertical_rise, mu) -> AscentState:
    """Ignition: the phase (vertical rise from the surface, steering at once for an abort), the
    engine, the clocks, the cut-off unscheduled, the fit window empty; the CSM's position at T_I
    from the LGC's CSM state vector (Kepler, ``lgc/kepler.py``)."""
    from lemsim.lgc.kepler import kepler_universal
    t_i = intercept_time(p, st)
    finite = jnp.isfinite(t_i)
    r_ci, _ = kepler_universal(p.csm_position_m, p.csm_velocity_mps, jnp.where(finite, t_i - p.csm_epoch_s, 0.0), mu)
    rise = _f64(vertical_rise) > 0.5
    return replace(st, phase=jnp.where(rise, ASC_VERTICAL_RISE, ASC_STEERING), engine=_f64(engine),
                   ignition_time_s=_f64(t_s), rise_end_s=_f64(t_s) + jnp.where(rise, p.vertical_rise_s, 0.0),
                   cutoff_time_s=_f64(jnp.inf), fit_w=jnp.zeros(FIT_SLOTS), fit_count=_f64(0.0),
                   tgo_s=_f64(0.0), csm_at_intercept_m=r_ci, planned_intercept_s=t_i)


def intercept_time(p: AscentParams, st: AscentState):
    """T_I in force: the pre-launch window's (``planned_intercept_s``) or the pad load."""
    return jnp.where(jnp.isnan(st.planned_intercept_s), p.intercept_time_s, st.planned_intercept_s)


def liftoff_time(p: AscentParams, st: AscentState):
    """Program 2's lift-off time: the pre-launch window's (``planned_liftoff_s``) or the pad load."""
    return jnp.where(jnp.isnan(st.planned_liftoff_s), p.ignition_time_s, st.planned_liftoff_s)


def steering_plane_normal(p: AscentParams, st: AscentState):
    """n̂ of the plane the ascent flies: with program 2's pre-launch on and great-circle steering
    (N-PL6 case II), the plane of the lift-off point and the CSM at intercept that the pre-launch
    chose (``AscentState.prelaunch.plane_normal``; its REFSMMAT is built on it); else the pad's
    ``plane_normal_m`` (3-D steering: the CSM's plane)."""
    pre = p.prelaunch
    gc = (pre.steering > 0.5) & (pre.window_enabled > 0.5) & (st.prelaunch.ok > 0.5)
    return jnp.where(gc, st.prelaunch.plane_normal, p.plane_normal_m)


def _rocket_now(p: AscentParams, st: AscentState, mass_kg, t_s, dt_cycle):
    """(V_e, τ, A_T, fit ok) for this cycle: the N-43 fit when it is in and well posed (each sample
    the ΔV of one cycle of ``dt_cycle``, ``ascent_fit_sample``), else the pre-loaded engine values
    with the LGC's mass (τ = V_e m/F)."""
    aps = st.engine == ENGINE_APS
    thrust = jnp.where(aps, p.aps_thrust_n, p.dps_thrust_n)
    ve0 = jnp.where(aps, p.aps_exhaust_velocity_mps, p.dps_exhaust_velocity_mps)
    tau0 = ve0 * mass_kg / thrust
    fit = fit_exhaust_velocity_and_tau(st.fit_t_s, jnp.full(FIT_SLOTS, dt_cycle), st.fit_dv_mps, st.fit_w, t_s)
    use = (p.use_fit > 0.5) & (fit.ok > 0.5) & (st.fit_count >= p.fit_min_samples) & (fit.tau_s > 0.0) \
        & (fit.ve_mps > 0.0)
    ve = jnp.where(use, fit.ve_mps, ve0)
    tau = jnp.where(use, fit.tau_s, tau0)
    return ve, tau, ve / tau, use.astype(jnp.float64)


def ascent_guidance(p: AscentParams, st: AscentState, r, v, gravity_fn, mu, site_radius_m, t_s, mass_kg,
                    dt_cycle, passes: int = 2):
    """One 2-s cycle of powered-ascent guidance from the LGC's state vector (r, v, M axes).

    1. V_e, τ and A_T (N-43 fit or pre-loaded);
    2. ``passes`` times: the designated burnout point r_BO a T_GO ahead (radius r_D = site
       radius + h_BO, in the target plane, the central angle travelled at the mean of the
       present and target horizontal speeds; mode a: the present state carried T_GO ahead under
       ḡ plus the zero-g distance of N-49 along V̄_G), V_req there (mode b: ṙ_D r̂_BO + v_hD ŷ_BO;
       mode a: Lambert from r_BO to the CSM at T_I in t_ff = T_I − (t + T_GO), N-42/N-30), the
       mean gravity ḡ over the burn (the LGC's gravity at r and r_BO), V̄_G = V_req − (V + ḡ T_GO)
       (N-PA2) and T_GO from N-41 on |V̄_G|;
    3. the LVLH commands (N-44 … N-46, N-50): radial to r_D and ṙ_D, out of plane to the plane
       with V_req's out-of-plane rate, downrange the rest of A_T; the thrust direction;
    4. vertical rise (thrust up) until ``rise_end_s``; (T_GO)min hold: below ``tgo_min_s`` the
       thrust is held along the V̄_G of the cycle the hold began (the N-50 coefficients grow as
       1/T_GO² near burnout);
    5. the cut-off (N-47, N-51): T_E = ΔV_tail/A_T; when T_GO − T_E falls inside the next cycle
       the engine-off signal is scheduled for t + T_GO − T_E (the per-frame check in
       :func:`ascent_cutoff` sends it).

    Returns the new state.
    """
    from lemsim.lgc.lambert import lambert
    active = (st.phase >= ASC_VERTICAL_RISE) & (st.phase < ASC_CUTOFF)
    ve, tau, a_t, fit_use = _rocket_now(p, st, mass_kg, t_s, dt_cycle)
    n = _unit(steering_plane_normal(p, st))
    r_p = r - dot3(r, n) * n
    x = _unit(r_p)
    y = _unit(jnp.cross(n, x))
    rn = safe_norm(r)
    r_d = site_radius_m + p.target_altitude_m
    vh = dot3(v, y)
    g_now = gravity_fn(r)
    mode_a = p.mode > 0.5
    tgo = jnp.where(st.tgo_s > 0.0, jnp.maximum(st.tgo_s - dt_cycle, 0.0), 0.5 * tau)
    valid = _f64(1.0)
    r_bo = r
    v_req = v
    vg = jnp.zeros(3)
    for _ in range(passes):
        dtheta = 0.5 * (vh + p.target_horizontal_speed_mps) * tgo / (0.5 * (rn + r_d))
        x_bo = jnp.cos(dtheta) * x + jnp.sin(dtheta) * y
        y_bo = -jnp.sin(dtheta) * x + jnp.cos(dtheta) * y
        # designated burnout point: mode (b) at the target radius in the plane; mode (a) the
        # present state carried T_GO ahead under ḡ and the zero-g distance along V̄_G (N-49)
        g_bar0 = 0.5 * (g_now + gravity_fn(r_d * x_bo))
        r_pred = r + v * tgo + 0.5 * g_bar0 * tgo * tgo + zero_g_distance(tgo, ve, tau) * _unit(
            jnp.where(jnp.sum(vg * vg) > 0.0, vg, y))
        r_bo = jnp.where(mode_a, r_pred, r_d * x_bo)
        v_req_b = p.target_radial_rate_mps * x_bo + p.target_horizontal_speed_mps * y_bo
        t_ff = intercept_time(p, st) - (t_s + tgo)                     # N-42
        t_ff_s = jnp.where(mode_a & jnp.isfinite(t_ff), t_ff, 1000.0)
        sol = lambert(r_bo, jnp.where(mode_a, st.csm_at_intercept_m, r_bo + 1e5 * y_bo), t_ff_s, mu, normal=n)
        valid = jnp.where(mode_a, sol.valid, 1.0)
        v_req = jnp.where(mode_a & (sol.valid > 0.5), sol.v1_mps, v_req_b)
        g_bar = 0.5 * (g_now + gravity_fn(r_bo))
        vg = velocity_to_be_gained(v_req, v, g_bar, tgo)               # N-PA2
        tgo, _ = tgo_rocket_equation(safe_norm(vg), ve, tau, tgo)      # N-41
    # N-50 in LVLH (N-44, N-45), back to M axes (N-46)
    b = lvlh_from_platform(r, n)
    rdot = dot3(v, b[0])
    rdot_d = dot3(v_req, _unit(r_bo))
    z = dot3(r, n)
    zdot = dot3(v, n) - dot3(v_req, n)
    a_lvlh, _, _ = lvlh_acceleration_command(rn, rdot, r_d, rdot_d, z, zdot, effective_gravity(r, v, mu),
                                             a_t, jnp.maximum(tgo, 1.0))
    u_steer = _unit(lvlh_to_platform(b, a_lvlh))
    rising = t_s < st.rise_end_s - 1e-9
    hold = (tgo < p.tgo_min_s) | (st.phase == ASC_TGO_HOLD)
    # N-47, N-51: the engine-off signal is scheduled T_E early
    dv_tail = jnp.where(st.engine == ENGINE_APS, p.aps_tail_off_impulse_ns, p.dps_tail_off_impulse_ns) / mass_kg
    t_e = tail_off_time(dv_tail, a_t)
    # (T_GO)min hold: the thrust direction frozen along the V̄_G of the cycle the hold began
    entering = hold & (st.phase != ASC_TGO_HOLD)
    u_hold = hold_direction(_unit(vg), _unit(st.vg_mps), st.u_cmd, tgo, t_e, dt_cycle)
    u = jnp.where(rising, _unit(r), jnp.where(entering, u_hold, jnp.where(hold, st.u_cmd, u_steer)))
    phase = jnp.where(rising, ASC_VERTICAL_RISE, jnp.where(hold, ASC_TGO_HOLD, ASC_STEERING))
    due = (tgo - t_e < dt_cycle - 1e-9) & ~rising & ~jnp.isfinite(st.cutoff_time_s)
    cutoff = jnp.where(due, t_s + jnp.maximum(tgo - t_e, 0.0), st.cutoff_time_s)
    new = replace(st, phase=phase, tgo_s=tgo, vg_mps=vg, u_cmd=u, burnout_m=r_bo, required_velocity_mps=v_req,
                  cutoff_time_s=cutoff, tail_off_s=t_e, ve_mps=ve, tau_s=tau, fit_ok=fit_use, lambert_valid=valid)
    return tree_where(active, new, st)


def hold_direction(u_vg, u_vg_prev, u_steer_prev, tgo, t_e, dt_cycle):
    """The (T_GO)min hold's frozen thrust direction (N-50): ``u_vg``, the unit V̄_G of the cycle the
    hold begins, in value. Its derivative is the mean over where the 2-s cycle falls (DAP-9's
    kind: a derivative model, the values bit for bit): the hold begins at the first cycle with
    T_GO < (T_GO)min, so a run whose T_GO is δT_GO shorter holds from the same cycle for δT_GO
    less (the pathwise derivative) but on average begins δT_GO earlier and holds as long. Begun
    one cycle earlier, the hold would have frozen û_{k−1} (``u_vg_prev``, the previous cycle's
    V̄_G) from t − Δt instead of flying that cycle's steering ``u_steer_prev`` there, and held it
    instead of û_k: a velocity at cut-off a [Δt (û_{k−1} − u_steer) + (T_GO − T_E)(û_{k−1} − û_k)]
    apart. A run δT_GO shorter does that with probability −δT_GO/Δt; the held direction's tangent
    carries it spread over the hold, δT_GO [(û_k − û_{k−1})/Δt − (û_{k−1} − u_steer)/(T_GO − T_E)].
    Tested against a one-variable sweep of the ascent (tests/test_ascent_closed_loop.py)."""
    sg = lax.stop_gradient
    t_hold = jnp.maximum(tgo - t_e, 0.5)
    slope = (u_vg - u_vg_prev) / dt_cycle - (u_vg_prev - u_steer_prev) / t_hold
    slope = jnp.where(jnp.isfinite(slope), slope, 0.0)
    return value_with_derivative(u_vg, u_vg + sg(slope) * (tgo - sg(tgo)))


def ascent_fit_sample(st: AscentState, t_s, dv_sensed_mps, dt_cycle, engine_on, settle_s=10.0) -> AscentState:
    """Add this cycle's sensed |ΔV| to the N-43 window (ring buffer of FIT_SLOTS cycles) while the
    engine burns, from ``settle_s`` after the vertical rise on (ours: the build-up, and the
    pitch-over whose rotation the PIPAs, off the CG, sense as acceleration, stay out of the fit;
    after an abort, from ``settle_s`` after ignition)."""
    take = (engine_on > 0.5) & (t_s - dt_cycle >= st.rise_end_s + settle_s - 1e-9) & (st.phase < ASC_CUTOFF) \
        & (st.phase > ASC_INACTIVE)
    i = jnp.mod(st.fit_count, FIT_SLOTS).astype(jnp.int32)
    onehot = (jnp.arange(FIT_SLOTS) == i) & take
    return replace(st, fit_t_s=jnp.where(onehot, t_s - 0.5 * dt_cycle, st.fit_t_s),
                   fit_dv_mps=jnp.where(onehot, dv_sensed_mps, st.fit_dv_mps),
                   fit_w=jnp.where(onehot, 1.0, st.fit_w), fit_count=st.fit_count + take.astype(jnp.float64))


def ascent_cutoff(st: AscentState, t_s, dt_s=0.0) -> tuple[AscentState, Array]:
    """Per base frame (N-47, N-51): the engine-off signal at the scheduled time. Returns the
    state (phase 4 once off) and the engine-on level of the frame [t, t + dt): 1 before the
    cut-off, in the frame the signal falls in the fraction of the frame before it (the LGC times
    the signal itself, as Apollo's TIME6 did; the APS's first-order response keeps the impulse of
    the fractional command, so the burn is exactly as long as scheduled), 0 after."""
    burning = (st.phase >= ASC_VERTICAL_RISE) & (st.phase < ASC_CUTOFF)
    t_end = _f64(t_s) + _f64(dt_s)
    off = burning & (t_end >= st.cutoff_time_s - 1e-9)
    frac = jnp.clip((st.cutoff_time_s - t_s) / jnp.where(_f64(dt_s) > 0.0, dt_s, 1.0), 0.0, 1.0)
    level = jnp.where(off, jnp.where(_f64(dt_s) > 0.0, frac, 0.0), 1.0)
    phase = jnp.where(off, ASC_CUTOFF, st.phase)
    return replace(st, phase=phase), jnp.where(burning, level, 0.0)


def thrust_attitude(u_cmd_m, plane_normal_m):
    """Body-from-M attitude with body X along the thrust direction u, body Y toward −n̂ (the
    crew's right when facing downrange, heads up) made normal to X, Z = X × Y (forward, toward
    downrange: the LM pitches over forward, windows downrange)."""
    x = _unit(_f64(u_cmd_m))
    yy = -_unit(_f64(plane_normal_m))
    y = _unit(yy - dot3(yy, x) * x)
    return jnp.stack([x, y, jnp.cross(x, y)], -2)
