"""The LGC's rendezvous navigation and guidance program (program 3): the seed's midcourse
guidance (seed lines 2330–2764) and terminal guidance (2764–2836), closed loop.

Labels MC-n / TG-n are those of ../shared/seed/UNBUILT.md §B/§C (the OCR's box numbers beside
them); the estimator's equations (MC-1 … MC-11) are in :mod:`lemsim.lgc.estimator`. This module
wires them into the LGC and adds the guidance:

* **MC-12 re-initialisation.** Every ``est.observation_interval_s`` (60 s, L.2528) the LGC's
  navigated state (average-G, PIPA-sensed thrust included: NAV-2…4) is the extrapolated
  estimate x⁻ (platform axes, the biases held); the covariance is carried by Φ from the last
  observation (technique 1 or 2, MC-8/MC-9, through the estimate of the last observation), the
  RR reading of the cycle processed (MC-3…MC-11) and the best estimate re-initialises the
  navigation (L.2596–2598). Readings that are not data good are skipped (the covariance still
  grows).
* **MC-13 midcourse correction.** At the scheduled times after the program's start (t_cor,
  L.1014; ``correction_delays_s``), V_req by Lambert (N-20…N-23, :func:`lemsim.lgc.lambert.lambert`,
  the one Lambert) from the LGC's position to the LGC's CSM at T_I, V̄_G = V_req − V; recomputed
  every 2-s cycle of the burn and decremented by the PIPA ΔV between cycles.
* **MC-14 cross-product steering.** Ω = K (t̂ × V̄_G)/|V̄_G| (t̂ the thrust axis: body +X, or
  +Z for the Z jets, from the LGC's CDU attitude), limited to ``max_rate_radps``; the sign makes
  dt̂/dt = Ω × t̂ turn t̂ onto V̂_G (tested). The gain K is not given: ``steer_gain_per_s``.
* **MC-15 (box 52) gimbal-rate commands** relative to platform axes (L.2756–2758): the rates
  of the sheet-L gimbal angles (θ, ψ, φ) that turn the body at Ω_P (:func:`gimbal_rate_commands`;
  tested against the kinematics of d′ by finite differences).
  The DAP integrates them each 0.1-s cycle into its gimbal-angle (attitude) command (the DAP's
  rate-command mode) and holds the attitude between.
* **Thrust**: the engine-choice table (TG-5 "20", thresholds not given: ``aps_min_dv_mps``,
  ``rcs4_min_dv_mps``, ``rcs3_min_dv_mps``): APS, or RCS +X with 4, 3 or 2 jets (the 2-jet pair
  diagonal, its torques cancelling; the 3-jet row adds one jet whose moment the attitude jets
  hold; by default its band is empty); thrust once t̂ is within
  ``align_tol_rad`` of V̂_G, cut off when the remaining V̄_G · t̂ reaches 0 (RCS: the last DAP
  cycle's on-time = what is left / the jets' acceleration; APS: T_E early for the tail-off, N-47).
* **TG-1 (10)** 9×9 → 6×6 after the last midcourse correction (or below ``terminal_range_m``:
  the OCR's "x̄_ref = 25 n.mi." is ambiguous, default off): Φ and E reduced to the upper-left
  6×6 block (the bias rows and columns zeroed: the biases are no longer estimated);
  **TG-3 (12)** the biases held at their values (``terminal_bias_zero`` 0, default) or zeroed (1);
  **TG-2 (11)** the measurement set becomes ``terminal_measurement_set`` (range rate in).
* **TG-4 (13)** at each LOS range gate ρ_j (``gates_m``) a new T_I = t + ρ/ρ̇_D,j
  (``gate_rates_mps``), Lambert to the CSM there and a correction as MC-13.
* **TG-4d (derivative model, this project's; values bit for bit).** A gate (and the braking
  range) acts at the first 2-s cycle inside it, so across a dispersion of what the LGC measures
  its burn starts, on average over where the cycle falls, δt* = −δ(ρ − ρ_j)/ρ̇ later, and its T_I
  moves by δt* (ρ ≈ ρ_j where it acts); the pathwise derivative would hold the cycle (δT_I =
  δρ/ρ̇_D, the burn where it was). δt* rides to the burn's first pulse as a value-0 carrier
  (``onset_shift_s``, a constant 0 after it) and shortens each +X or −X jet's pulse that fills
  the cycle by it: the thrust starts δt* later and the closed loop on V̄_G ends it later (a
  shorter pulse moves within its cycle and keeps its on-time; a translation's Y and Z pairs are
  not moved, whose moment about the CG would put a torque into the derivative that the relay's
  limit cycle does not have; an APS burn's start is not moved: the gates' burns are RCS ones by
  TG-5's table). Where the burn's jets fire, the DAP's merge with the attitude jets carries the
  burn's derivative (``lgc.computer._dap_cycle``). The rendezvous's final-range derivative was
  twice the Monte Carlo's without them (docs/performance.md, session 21).
* **Small corrections** (chosen): below ``steer_min_dv_mps`` (1 m/s) a correction is flown by RCS
  translation along the body axes without turning (the direction of a small V̄_G wanders with
  each re-initialisation of the navigation, and the turn would cost more than the burn).
* **Braking and station-keeping** (chosen; the seed's docking regime < 530 ft, L.144): inside
  ``brake_range_m`` V̄_G = v_C − v_L, flown by RCS translation along the body axes without
  turning (+X/−X four jets, ±Y, ±Z two), then held: a new translation whenever the estimated
  relative speed exceeds ``stationkeep_deadband_mps``.

The RR antenna is designated from the LGC's estimate (RR-2 angles of ρ in its body axes) with
auto-track on. All switches are array leaves; fixed-size schedules (inf: unused).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from lemsim.lgc import estimator as est_mod
from lemsim.lgc.kepler import kepler_universal
from lemsim.lgc.lambert import lambert
from lemsim.numerics import dot3, matvec3, value_with_derivative
from lemsim.pgns.imu import euler_angles, euler_dcm
from lemsim.pytree import pytree_dataclass, replace, tree_where
from lemsim.sensors.rendezvous_radar import pointing_angles
from lemsim.units import DEG, FT, LBF

Array = jnp.ndarray

N_CORRECTIONS = 4          # midcourse schedule slots
N_GATES = 3                # terminal range gates (the seed's ρ₁, ρ₂, ρ₃)
N_LOG = 16                 # burns recorded (time, commanded and sensed Δv)

#: program stage
STAGE_OFF, STAGE_MIDCOURSE, STAGE_TERMINAL, STAGE_STATIONKEEP = 0.0, 1.0, 2.0, 3.0
#: burn state
BURN_NONE, BURN_ORIENT, BURN_THRUST, BURN_TRANSLATE = 0.0, 1.0, 2.0, 3.0
#: engine codes (TG-5)
ENGINE_NONE, ENGINE_APS, ENGINE_RCS2, ENGINE_RCS3, ENGINE_RCS4 = 0.0, 1.0, 2.0, 3.0, 4.0


def _f(x):
    return jnp.asarray(x, dtype=jnp.float64)


def _unit(v):
    n = jnp.sqrt(dot3(v, v))
    return v / jnp.maximum(n, 1e-300)


def _x_pair_mask():
    """The two +X jets of diagonally opposite quads (their torques cancel about the quad
    centre): the 2-jet +X translation of TG-5."""
    from lemsim.vehicle.propulsion import PropulsionParams
    pp = PropulsionParams.default()
    d = np.asarray(pp.rcs_jet_direction)
    pos = np.asarray(pp.rcs_jet_position_m)
    idx = [i for i in range(16) if d[i, 0] > 0.5]
    best = None
    for a in range(len(idx)):
        for b in range(a + 1, len(idx)):
            s = np.abs(pos[idx[a], 1:] + pos[idx[b], 1:]).sum()
            if best is None or s < best[0]:
                best = (s, idx[a], idx[b])
    m = np.zeros(16)
    m[[best[1], best[2]]] = 1.0
    return m


def _x_three_mask():
    """The 3-jet +X translation of TG-5: the diagonal pair and the first of the other two +X jets
    (their torque is the third jet's moment, which the attitude jets hold)."""
    from lemsim.vehicle.propulsion import PropulsionParams
    d = np.asarray(PropulsionParams.default().rcs_jet_direction)
    m = _x_pair_mask()
    third = [i for i in range(16) if d[i, 0] > 0.5 and m[i] < 0.5][0]
    m[third] = 1.0
    return m


@pytree_dataclass
class RendezvousParams:
    """Pad loads and switches of the rendezvous program (SI; array leaves)."""

    est: est_mod.EstimatorParams
    auto_start: Array            # 1: start by itself after a mode-(a) ascent cut-off
    start_delay_s: Array         # … this long after the cut-off signal (the tail-off)
    start_time_s: Array          # start at this time (program 3 set by scenario; inf: never)
    intercept_time_s: Array      # T_I (s from the epoch) of the midcourse phase
    sigma_position_m: Array      # E(t₀) at burnout (L.2502): WRENDPOS 2,000 ft [LGC via secondary]
    sigma_velocity_mps: Array    # WRENDVEL 2 ft/s
    sigma_bias: Array            # (3,) range (m), azimuth, elevation (rad): chosen 30 ft, 5 mrad, 5 mrad
    correction_delays_s: Array   # (N_CORRECTIONS,) t_cor after the start, ascending
    n_corrections: Array         # how many of them are scheduled (the rest unused)
    min_correction_mps: Array    # corrections smaller than this are skipped
    steer_min_dv_mps: Array      # smaller corrections are flown by RCS translation without turning (1 m/s)
    steer_gain_per_s: Array      # K of the cross-product steering (chosen 0.25 /s)
    max_rate_radps: Array        # |Ω| limit (chosen 3°/s)
    align_tol_rad: Array         # thrust once t̂ is this close to V̂_G (chosen 5°)
    thrust_axis: Array           # 0: body +X (APS, +X jets), 2: body +Z (Z jets)
    aps_min_dv_mps: Array        # TG-5: APS at or above this |V̄_G| (chosen 15 m/s)
    rcs4_min_dv_mps: Array       # TG-5: four +X jets at or above this (chosen 1 m/s)
    rcs3_min_dv_mps: Array       # TG-5: three +X jets at or above this (below rcs4), else two (chosen 1 m/s: no 3-jet band)
    rcs_thrust_n: Array          # one jet (pad load, 100 lbf)
    terminal_range_m: Array      # TG-1 alternative trigger (range below this; default 0: off)
    terminal_measurement_set: Array  # (4,) TG-2: range, range rate, A, E in the terminal phase
    terminal_bias_zero: Array    # TG-3: 0 biases held, 1 zeroed at terminal initiation
    gates_m: Array               # (N_GATES,) TG-4 LOS range gates, descending (inf: unused)
    gate_rates_mps: Array        # (N_GATES,) desired closing rates ρ̇_D at the gates
    brake_range_m: Array         # braking to station-keeping inside this range (chosen 130 m)
    stationkeep_deadband_mps: Array  # re-null the relative velocity above this (chosen 0.1 m/s)
    translate_min_s: Array       # a translation axis fires only for on-times above this (14 ms)
    x_pair: Array                # (16,) the two-jet +X selection
    x_three: Array               # (16,) the three-jet +X selection

    @classmethod
    def default(cls) -> "RendezvousParams":
        inf = jnp.inf
        return cls(est=est_mod.EstimatorParams.default(), auto_start=_f(1.0), start_delay_s=_f(10.0),
                   start_time_s=_f(inf), intercept_time_s=_f(inf),
                   sigma_position_m=_f(2000.0 * FT), sigma_velocity_mps=_f(2.0 * FT),
                   sigma_bias=_f([30.0 * FT, 5.0e-3, 5.0e-3]),
                   correction_delays_s=_f([900.0, 1700.0, inf, inf]), n_corrections=_f(2.0),
                   min_correction_mps=_f(0.03), steer_min_dv_mps=_f(1.0),
                   steer_gain_per_s=_f(0.25), max_rate_radps=_f(3.0 * DEG), align_tol_rad=_f(5.0 * DEG),
                   thrust_axis=_f(0.0), aps_min_dv_mps=_f(15.0), rcs4_min_dv_mps=_f(1.0),
                   rcs3_min_dv_mps=_f(1.0),
                   rcs_thrust_n=_f(100.0 * LBF), terminal_range_m=_f(0.0),
                   terminal_measurement_set=_f([1.0, 1.0, 1.0, 1.0]), terminal_bias_zero=_f(0.0),
                   gates_m=_f([8000.0, 3000.0, 1000.0]), gate_rates_mps=_f([20.0, 10.0, 4.0]),
                   brake_range_m=_f(130.0), stationkeep_deadband_mps=_f(0.1), translate_min_s=_f(0.014),
                   x_pair=_f(_x_pair_mask()), x_three=_f(_x_three_mask()))


@pytree_dataclass
class RendezvousState:
    """The program's erasable."""

    stage: Array
    burn: Array
    engine: Array
    lambert_target: Array        # 1: the burn's V_G is Lambert's to T_I; 0: v_C − v_L (braking, holding)
    start_s: Array
    est: est_mod.EstimatorState  # x̂ (9,) and E (9, 9) at the last observation, platform axes
    last_obs_s: Array
    n_obs: Array
    residuals: Array             # (4,) last δq
    processed: Array             # (4,) last processed mask
    reduced: Array               # 1 after TG-1
    next_correction: Array
    gate: Array                  # index of the next gate
    t_i_s: Array                 # present intercept time
    vg_mps: Array                # (3,) V̄_G of the last 2-s cycle, M axes
    rate_cmd_radps: Array        # (3,) box-52 gimbal-rate command (θ̇, ψ̇, φ̇)
    gimbal_cmd_rad: Array        # (3,) integrated gimbal-angle command (θ, ψ, φ)
    aps_on: Array
    burn_start_s: Array
    burn_dv_mps: Array           # sensed |ΔV| of the burn in progress
    total_dv_mps: Array          # sensed |ΔV| of every burn so far
    fired: Array                 # 1 if the burn's jets or the APS fired since the last 2-s cycle
    log_t_s: Array               # (N_LOG,) burn start times (nan: none)
    log_dv_cmd_mps: Array        # (N_LOG,) |V̄_G| at the start
    log_dv_mps: Array            # (N_LOG,) sensed |ΔV| of the burn
    n_log: Array
    rr_cmd_rad: Array            # (2,) designated shaft, trunnion
    onset_shift_s: Array         # 0 in value; its derivative the start time's of a gate's or the braking's burn
                                 # until its first pulse fires (TG-4d; a constant 0 otherwise)


def pad_load_problems(p: RendezvousParams) -> list[tuple[str, str]]:
    """``(field, why)`` for each pad load program 3 cannot fly as meant (the scenario refuses
    them): a schedule of more corrections than its slots, delays that are not ascending, range
    gates not descending or not positive (inf: unused), a desired closing rate that is not a
    positive speed."""
    out = []
    n = float(p.n_corrections)
    if not (0.0 <= n <= N_CORRECTIONS and n == round(n)):
        out.append(("n_corrections", f"must be a whole number from 0 to {N_CORRECTIONS} (got {n:g})"))
    else:
        d = np.asarray(p.correction_delays_s, float)[:int(n)]
        if not (np.all(np.isfinite(d)) and np.all(d >= 0.0) and np.all(np.diff(d) > 0.0)):
            out.append(("correction_delays_s", f"the first {int(n)} (n_corrections) must be finite, ≥ 0 and "
                                               f"ascending (got {d.tolist()})"))
    g = np.asarray(p.gates_m, float)
    used = g[np.isfinite(g)]
    if np.any(g <= 0.0) or np.any(np.diff(used) >= 0.0) or not np.all(np.isfinite(g[:used.size])):
        out.append(("gates_m", f"the used gates must be positive and descending, the unused ones inf after "
                               f"them (got {g.tolist()})"))
    rates = np.asarray(p.gate_rates_mps, float)[np.isfinite(g)]
    if np.any(~(rates > 0.0)):
        out.append(("gate_rates_mps", f"a desired closing rate is a positive speed, one per used gate "
                                      f"(got {np.asarray(p.gate_rates_mps, float).tolist()})"))
    return out


def rendezvous_initial() -> RendezvousState:
    z = _f(0.0)
    return RendezvousState(
        stage=z, burn=z, engine=z, lambert_target=z, start_s=_f(jnp.nan),
        est=est_mod.EstimatorState(x=jnp.zeros(9), cov=jnp.eye(9)), last_obs_s=_f(-jnp.inf), n_obs=z,
        residuals=jnp.zeros(4), processed=jnp.zeros(4), reduced=z, next_correction=z, gate=z,
        t_i_s=_f(jnp.inf), vg_mps=jnp.zeros(3), rate_cmd_radps=jnp.zeros(3), gimbal_cmd_rad=jnp.zeros(3),
        aps_on=z, burn_start_s=_f(jnp.nan), burn_dv_mps=z, total_dv_mps=z, fired=z,
        log_t_s=jnp.full(N_LOG, jnp.nan), log_dv_cmd_mps=jnp.zeros(N_LOG), log_dv_mps=jnp.zeros(N_LOG), n_log=z,
        rr_cmd_rad=jnp.zeros(2), onset_shift_s=z)


# --- MC-14, MC-15 -----------------------------------------------------------------------------

def cross_product_steering(thrust_axis_m, vg_mps, gain_per_s, max_rate_radps):
    """(MC-14) Ω = K (t̂ × V̄_G)/|V̄_G|, |Ω| ≤ max (inertial axes of t̂ and V̄_G)."""
    w = gain_per_s * jnp.cross(_unit(thrust_axis_m), _unit(vg_mps))
    n = jnp.sqrt(dot3(w, w))
    return w * jnp.minimum(1.0, max_rate_radps / jnp.maximum(n, 1e-300))


def gimbal_rate_commands(omega_platform, gimbal_rad):
    """(MC-15, box 52, L.2756–2758) gimbal-angle rates of d′ = rot_x(φ) rot_z(ψ) rot_y(θ) (sheet L)
    that turn the body at Ω (platform axes) relative to the platform. The seed's rows, in its
    order (φ̇, θ̇, ψ̇): φ̇ = sec ψ (cos θ Ω₁ − sin θ Ω₃), θ̇ = −tan ψ (cos θ Ω₁ − sin θ Ω₃) + Ω₂,
    ψ̇ = sin θ Ω₁ + cos θ Ω₃. Returns (θ̇, ψ̇, φ̇), the order of the CDU angles."""
    th, ps = gimbal_rad[0], gimbal_rad[1]
    o1, o2, o3 = omega_platform[0], omega_platform[1], omega_platform[2]
    sec = 1.0 / jnp.cos(ps)
    tan = jnp.tan(ps)
    phi_dot = jnp.cos(th) * sec * o1 - jnp.sin(th) * sec * o3
    th_dot = -jnp.cos(th) * tan * o1 + o2 + jnp.sin(th) * tan * o3
    ps_dot = jnp.sin(th) * o1 + jnp.cos(th) * o3
    return jnp.stack([th_dot, ps_dot, phi_dot])


def engine_choice(p: RendezvousParams, dv_mps):
    """(TG-5, L.2808–2813) the seed's rows, largest ΔV first: APS at or above
    ``aps_min_dv_mps``, RCS four jets at or above ``rcs4_min_dv_mps``, three at or above
    ``rcs3_min_dv_mps``, else two. The seed names the rows ("ASCENT ENGINE", "RCS JETS 2 ΔV,
    RCS JETS 3 ΔV, RCS JETS 4 ΔV") but gives no thresholds: they are chosen (15, 1, 1 m/s; the
    3-jet band empty by default — three +X jets torque the vehicle — set rcs3 below rcs4 to
    fly it)."""
    return jnp.where(dv_mps >= p.aps_min_dv_mps, ENGINE_APS,
                     jnp.where(dv_mps >= p.rcs4_min_dv_mps, ENGINE_RCS4,
                               jnp.where(dv_mps >= p.rcs3_min_dv_mps, ENGINE_RCS3, ENGINE_RCS2)))


def thrust_axis_m(p: RendezvousParams, body_from_m):
    """t̂ in M axes: body +X (row 1 of the attitude) or +Z (row 3) for the Z jets."""
    return jnp.where(p.thrust_axis > 1.0, body_from_m[2], body_from_m[0])


# --- the 2-s cycle ----------------------------------------------------------------------------

def csm_state_lgc(csm_r0, csm_v0, csm_epoch_s, t_s, mu):
    """The LGC's CSM state at ``t_s`` from its CSM state vector (B-20)."""
    return kepler_universal(csm_r0, csm_v0, t_s - csm_epoch_s, mu)


def lambert_vg(r, v, csm_r0, csm_v0, csm_epoch_s, t_s, t_i_s, mu, normal):
    """(MC-13, P-43…45) V̄_G = V_req − V, V_req by Lambert from r to the CSM at T_I."""
    r_ci, _ = csm_state_lgc(csm_r0, csm_v0, csm_epoch_s, t_i_s, mu)
    t_ff = jnp.maximum(t_i_s - t_s, 1.0)
    sol = lambert(r, r_ci, t_ff, mu, normal=normal)
    ok = sol.valid > 0.5
    return jnp.where(ok, sol.v1_mps - v, 0.0), ok


def observe(p: RendezvousParams, rs: RendezvousState, r_m, v_m, csm_r_m, csm_v_m, refsmmat, platform_from_body,
            rr, t_s):
    """(MC-3 … MC-12) one observation at ``t_s``: x⁻ from the LGC's navigated state (platform
    axes, the biases held), E by Φ from the last observation, the RR reading processed.
    Returns (state, r_m, v_m): the best estimate for the navigation (M axes)."""
    pe = p.est
    dt = t_s - rs.last_obs_s
    _, _, phi6 = est_mod.transition(pe, rs.est.x[:3], rs.est.x[3:6], dt)
    phi = est_mod.transition9(phi6)
    keep = jnp.concatenate([jnp.ones(6), jnp.full(3, 1.0 - rs.reduced)])
    phi = phi * keep[:, None] * keep[None, :]
    cov = est_mod._mm(est_mod._mm(phi, rs.est.cov), phi.T) + jnp.diag(pe.process_noise * keep)
    x_pred = jnp.concatenate([matvec3(refsmmat, r_m), matvec3(refsmmat, v_m), rs.est.x[6:]])
    prior = est_mod.EstimatorState(x=x_pred, cov=est_mod._sym(cov))
    z, good = est_mod.rr_measurements(rr, platform_from_body)
    # the biases stay applied in the reduced filter (TG-3 "held constant at their value at terminal
    # initiation", or zeroed there): their rows and columns of E are 0, so they are no longer estimated
    mset = jnp.where(rs.reduced > 0.5, p.terminal_measurement_set, pe.measurement_set)
    pe_now = replace(pe, measurement_set=mset)
    post, info = est_mod.update(pe_now, prior, matvec3(refsmmat, csm_r_m), matvec3(refsmmat, csm_v_m), z, good)
    # the reduced filter: the bias rows and columns stay 0 (no bias states)
    post = replace(post, cov=post.cov * keep[:, None] * keep[None, :])
    new = replace(rs, est=post, last_obs_s=_f(t_s), n_obs=rs.n_obs + jnp.max(info["processed"]),
                  residuals=info["residuals"] * info["processed"], processed=info["processed"])
    return new, matvec3(refsmmat.T, post.x[:3]), matvec3(refsmmat.T, post.x[3:6])


def start(p: RendezvousParams, rs: RendezvousState, r_m, v_m, refsmmat, t_s, t_i_s, gimbal_rad):
    """Program start: E(t₀) (L.2502), x̂ from the navigation, midcourse stage, T_I."""
    e0 = est_mod.EstimatorState.initial(matvec3(refsmmat, r_m), matvec3(refsmmat, v_m), p.sigma_position_m,
                                        p.sigma_velocity_mps, p.sigma_bias)
    return replace(rendezvous_initial(), stage=_f(STAGE_MIDCOURSE), start_s=_f(t_s), est=e0, last_obs_s=_f(t_s),
                   t_i_s=_f(t_i_s), gimbal_cmd_rad=gimbal_rad, rr_cmd_rad=rs.rr_cmd_rad)


def _log_burn(rs: RendezvousState, t_s, dv_cmd):
    i = rs.n_log.astype(jnp.int32)
    slot = (jnp.arange(N_LOG) == i)
    return replace(rs, log_t_s=jnp.where(slot, t_s, rs.log_t_s), log_dv_cmd_mps=jnp.where(slot, dv_cmd, rs.log_dv_cmd_mps),
                   n_log=jnp.minimum(rs.n_log + 1.0, N_LOG))


def _close_burn(rs: RendezvousState, ending):
    """At a burn's end: coast, APS off, no rate command."""
    return replace(rs, burn=jnp.where(ending, BURN_NONE, rs.burn), aps_on=jnp.where(ending, 0.0, rs.aps_on),
                   rate_cmd_radps=jnp.where(ending, 0.0, rs.rate_cmd_radps))


def guidance_cycle(p: RendezvousParams, rs: RendezvousState, r_m, v_m, csm_r0, csm_v0, csm_epoch_s, normal,
                   body_from_m, refsmmat, gimbal_rad, t_s, mu):
    """One 2-s guidance cycle after the observation: terminal initiation (TG-1, TG-3), the burn
    schedule (MC-13 midcourse times, TG-4 gates, braking and station-keeping), V̄_G of the burn
    in progress, the steering (MC-14, MC-15) and the RR designate."""
    csm_r, csm_v = csm_state_lgc(csm_r0, csm_v0, csm_epoch_s, t_s, mu)
    rho = csm_r - r_m
    rng = jnp.sqrt(dot3(rho, rho))
    v_rel = csm_v - v_m
    coasting = rs.burn == BURN_NONE
    # TG-1 / TG-3: after the last midcourse correction (none left in the schedule), or inside
    # terminal_range_m
    idx = rs.next_correction.astype(jnp.int32)
    delays = p.correction_delays_s
    left = jnp.maximum(p.n_corrections - rs.next_correction, 0.0)
    term = (rs.stage == STAGE_MIDCOURSE) & coasting & ((left == 0) | (rng <= p.terminal_range_m))
    x = rs.est.x
    x = jnp.where(term & (p.terminal_bias_zero > 0.5), x.at[6:].set(0.0), x)
    rs = replace(rs, stage=jnp.where(term, STAGE_TERMINAL, rs.stage), reduced=jnp.where(term, 1.0, rs.reduced),
                 est=replace(rs.est, x=x, cov=jnp.where(term, rs.est.cov * jnp.concatenate(
                     [jnp.ones(6), jnp.zeros(3)])[:, None] * jnp.concatenate([jnp.ones(6), jnp.zeros(3)])[None, :],
                     rs.est.cov)))
    # the schedule (only while coasting)
    t_cor = rs.start_s + jnp.sum(jnp.where(jnp.arange(N_CORRECTIONS) == idx, delays, 0.0))
    mcc_due = coasting & (rs.stage == STAGE_MIDCOURSE) & (rs.next_correction < p.n_corrections - 0.5) \
        & (t_s >= t_cor - 1e-9)
    gidx = rs.gate.astype(jnp.int32)
    gate_r = jnp.sum(jnp.where(jnp.arange(N_GATES) == gidx, p.gates_m, 0.0))
    gate_rate = jnp.sum(jnp.where(jnp.arange(N_GATES) == gidx, p.gate_rates_mps, 0.0))
    gate_rate = jnp.where(gate_rate > 0.0, gate_rate, 1.0)       # past the last gate: unused
    gate_due = coasting & (rs.stage == STAGE_TERMINAL) & (gidx < N_GATES) & jnp.isfinite(gate_r) & (rng <= gate_r) \
        & (rng > p.brake_range_m)
    brake_due = coasting & (rs.stage == STAGE_TERMINAL) & (rng <= p.brake_range_m)
    sk_due = coasting & (rs.stage == STAGE_STATIONKEEP) & (jnp.sqrt(dot3(v_rel, v_rel)) > p.stationkeep_deadband_mps)
    # TG-4d (derivative model, values bit for bit): a gate or the braking range is acted on at the
    # first 2-s cycle inside it, so across a dispersion its burn starts, on average over where the
    # cycle falls, δt* = −δ(ρ − ρ_gate)/ρ̇ later, and its T_I = t + ρ/ρ̇_D with ρ ≈ ρ_gate moves by
    # δt* too; the pathwise derivative holds the cycle. δt* rides as a value-0 carrier to the burn's
    # first pulse (dap_cycle).
    closing = jax.lax.stop_gradient(jnp.minimum(dot3(rho, v_rel) / rng, -1e-3))   # the LGC's ρ̇ < 0
    edge = jnp.where(gate_due, gate_r, p.brake_range_m)
    shift = value_with_derivative(_f(0.0), -(rng - edge) / closing)
    t_i = jnp.where(gate_due, value_with_derivative(t_s + rng / gate_rate, t_s + shift + gate_r / gate_rate),
                    rs.t_i_s)
    vg_lam, ok = lambert_vg(r_m, v_m, csm_r0, csm_v0, csm_epoch_s, t_s, t_i, mu, normal)
    dv = jnp.sqrt(dot3(vg_lam, vg_lam))
    corr_new = (mcc_due | gate_due) & ok & (dv >= p.min_correction_mps)
    steer_new = corr_new & (dv >= p.steer_min_dv_mps)
    trans_new = (corr_new & ~steer_new) | brake_due | sk_due
    new_burn = steer_new | trans_new
    rs = replace(rs, next_correction=rs.next_correction + mcc_due.astype(jnp.float64),
                 gate=rs.gate + gate_due.astype(jnp.float64), t_i_s=t_i,
                 stage=jnp.where(brake_due, STAGE_STATIONKEEP, rs.stage))
    logged = _log_burn(rs, t_s, jnp.where(corr_new, dv, jnp.sqrt(dot3(v_rel, v_rel))))
    rs = tree_where(new_burn, replace(logged, burn=jnp.where(steer_new, BURN_ORIENT, BURN_TRANSLATE),
                                      lambert_target=corr_new.astype(jnp.float64),
                                      engine=jnp.where(steer_new, engine_choice(p, dv), ENGINE_RCS4),
                                      burn_start_s=_f(t_s), burn_dv_mps=_f(0.0), gimbal_cmd_rad=gimbal_rad,
                                      onset_shift_s=jnp.where(gate_due | brake_due, shift, 0.0)), rs)
    # V̄_G of the burn in progress (corrections: Lambert to T_I each cycle; braking and holding: v_rel)
    steering = (rs.burn == BURN_ORIENT) | (rs.burn == BURN_THRUST)
    vg = jnp.where(rs.burn == BURN_NONE, 0.0, jnp.where(rs.lambert_target > 0.5, vg_lam, v_rel))
    t_hat = thrust_axis_m(p, body_from_m)
    omega_m = cross_product_steering(t_hat, vg, p.steer_gain_per_s, p.max_rate_radps)
    rates = gimbal_rate_commands(matvec3(refsmmat, omega_m), rs.gimbal_cmd_rad)
    aligned = dot3(t_hat, _unit(vg)) >= jnp.cos(p.align_tol_rad)
    burn = jnp.where((rs.burn == BURN_ORIENT) & aligned, BURN_THRUST, rs.burn)
    rs = replace(rs, vg_mps=vg, rate_cmd_radps=jnp.where(steering, rates, 0.0), burn=burn,
                 aps_on=jnp.where((burn == BURN_THRUST) & (rs.engine == ENGINE_APS), 1.0, rs.aps_on))
    # RR designate: the LGC's LOS in its body axes (RR-2)
    return replace(rs, rr_cmd_rad=pointing_angles(matvec3(body_from_m, rho)))


def dap_cycle(p: RendezvousParams, rs: RendezvousState, dv_since_cycle_m, body_from_m, refsmmat, mass_kg,
              translation_select, jet_failed, aps_tail_off_dv_mps, cycle_s):
    """Per DAP cycle (0.1 s): the gimbal command integrated from the box-52 rates (rate-command
    mode) → attitude command; the jets of a thrusting RCS burn or a translation, on-time from what
    is left of V̄_G (V̄_G of the cycle less the PIPA ΔV since); the end of the burn. Returns
    (state, the attitude command body_from_m while steering, jets (16,) on-times)."""
    gim = rs.gimbal_cmd_rad + rs.rate_cmd_radps * cycle_s
    att = euler_dcm(gim) @ refsmmat
    vg = rs.vg_mps - dv_since_cycle_m
    t_hat = thrust_axis_m(p, body_from_m)
    along = dot3(vg, t_hat)
    axis = jnp.where(p.thrust_axis > 1.0, 2, 0)
    sel_plus = jnp.where(axis == 2, translation_select[2, 0], translation_select[0, 0])
    two = jnp.where(axis == 0, p.x_pair, sel_plus) * (1.0 - jet_failed)   # Z: the two +Z jets
    three = jnp.where(axis == 0, p.x_three, sel_plus) * (1.0 - jet_failed)
    mask = jnp.where(rs.engine == ENGINE_RCS4, sel_plus * (1.0 - jet_failed),
                     jnp.where(rs.engine == ENGINE_RCS3, three, two))
    n_jets = jnp.maximum(jnp.sum(mask), 1.0)
    acc = n_jets * p.rcs_thrust_n / mass_kg
    thrusting = rs.burn == BURN_THRUST
    rcs_burn = thrusting & (rs.engine != ENGINE_APS)
    def shifted(t_on):
        # TG-4d: the first pulse of a gate's or the braking's burn shortened by the start's shift
        # δt* (value 0) where it fills the cycle: a burn's thrust moved δt* later; a shorter pulse
        # moves within its cycle and keeps its on-time. A whole-frame pulse's derivative reaches the
        # jets halved (the frame's min(on-time, dt) at its tie, sim.step), so it is given twice. The
        # carrier is a constant 0 after that pulse and for every other burn.
        return t_on - jnp.where(t_on >= cycle_s, 2.0 * rs.onset_shift_s, 0.0)

    on = jnp.clip(along / acc, 0.0, cycle_s)
    jets_burn = mask * shifted(on) * rcs_burn
    end_rcs = rcs_burn & (along / acc <= cycle_s)
    end_aps = thrusting & (rs.engine == ENGINE_APS) & (along <= aps_tail_off_dv_mps)
    # translation: per body axis, the jets pushing along V̄_G's component, for its on-time
    vb = matvec3(body_from_m, vg)
    jets_tr = jnp.zeros(16)
    big = jnp.zeros(())
    for i in range(3):
        for k, sgn in ((0, 1.0), (1, -1.0)):
            m = translation_select[i, k] * (1.0 - jet_failed)
            a_i = jnp.maximum(jnp.sum(m), 1.0) * p.rcs_thrust_n / mass_kg
            t_on = jnp.clip(sgn * vb[i] / a_i, 0.0, cycle_s)
            t_on = jnp.where(t_on >= p.translate_min_s, t_on, 0.0)
            if i == 0:                 # TG-4d: the X jets only (the Y and Z pairs' moment about the CG)
                t_on = shifted(t_on)
            jets_tr = jnp.maximum(jets_tr, m * t_on)
            big = jnp.maximum(big, t_on)
    translating = rs.burn == BURN_TRANSLATE
    end_tr = translating & (big < cycle_s)
    jets = jets_burn + jets_tr * translating
    ending = end_rcs | end_aps | end_tr
    steering = (rs.burn == BURN_ORIENT) | thrusting
    fired = (jnp.sum(jets) > 0.0) | (rs.aps_on > 0.5)
    rs = replace(rs, gimbal_cmd_rad=jnp.where(steering, gim, rs.gimbal_cmd_rad),
                 fired=jnp.maximum(rs.fired, fired.astype(jnp.float64)),
                 onset_shift_s=jnp.where(fired, 0.0, rs.onset_shift_s))
    rs = _close_burn(rs, ending)
    return rs, att, jets


def add_sensed_dv(rs: RendezvousState, dv_cycle_mps):
    """At a 2-s cycle: the cycle's sensed |ΔV| into the burn, the total and the burn's log slot
    when the burn's jets or the APS fired since the last cycle (the APS tail-off included)."""
    add = jnp.where(rs.fired > 0.5, dv_cycle_mps, 0.0)
    burn_dv = rs.burn_dv_mps + add
    slot = jnp.arange(N_LOG) == (rs.n_log - 1.0).astype(jnp.int32)
    return replace(rs, burn_dv_mps=burn_dv, total_dv_mps=rs.total_dv_mps + add, fired=_f(0.0),
                   log_dv_mps=jnp.where(slot & (rs.n_log > 0.5), burn_dv, rs.log_dv_mps))


# --- telemetry --------------------------------------------------------------------------------

def rendezvous_channels(rs: RendezvousState) -> dict:
    """``rdv.*`` channels the LGC alone can give (the estimate errors are in ``sim.step``)."""
    sig = jnp.sqrt(jnp.maximum(jnp.diagonal(rs.est.cov), 0.0))
    out = {"rdv.stage": rs.stage, "rdv.burn": rs.burn, "rdv.engine": rs.engine, "rdv.intercept_time_s": jnp.where(jnp.isfinite(rs.t_i_s), rs.t_i_s, 0.0),
           "rdv.v_g_mps": jnp.sqrt(dot3(rs.vg_mps, rs.vg_mps)), "rdv.observations": rs.n_obs,
           "rdv.reduced": rs.reduced, "rdv.burns": rs.n_log, "rdv.burn_delta_v_mps": rs.total_dv_mps,
           "rdv.bias_range_m": rs.est.x[6], "rdv.bias_azimuth_deg": rs.est.x[7] / DEG,
           "rdv.bias_elevation_deg": rs.est.x[8] / DEG,
           "rdv.residual_range_m": rs.residuals[0], "rdv.residual_range_rate_mps": rs.residuals[1],
           "rdv.residual_azimuth_deg": rs.residuals[2] / DEG, "rdv.residual_elevation_deg": rs.residuals[3] / DEG}
    for i, a in enumerate("xyz"):
        out[f"rdv.sigma3_position_{a}_m"] = 3.0 * sig[i]
        out[f"rdv.sigma3_velocity_{a}_mps"] = 3.0 * sig[3 + i]
    return out


#: (name, unit, frame, description): the LGC's rendezvous channels and the estimate errors
#: that ``sim.step.telemetry`` adds from the truth.
RDV_CHANNELS: list[tuple[str, str, str, str]] = [
    ("rdv.stage", "1", "-", "Rendezvous program stage: 0 off, 1 midcourse, 2 terminal, 3 braking / station-keeping."),
    ("rdv.burn", "1", "-", "Burn state: 0 none, 1 turning onto V_G (MC-14), 2 thrusting, 3 RCS translation."),
    ("rdv.engine", "1", "-", "Engine of the burn (TG-5): 1 APS, 2, 3 or 4 RCS +X jets."),
    ("rdv.intercept_time_s", "s", "-", "Present intercept time T_I (s from the epoch; new at each gate, TG-4)."),
    ("rdv.v_g_mps", "m/s", "M", "|V_G| of the last 2-s cycle (MC-13; v_C − v_L while translating)."),
    ("rdv.observations", "1", "-", "RR observations processed (MC-10)."),
    ("rdv.reduced", "1", "-", "1 once the estimator is reduced to 6×6 (TG-1)."),
    ("rdv.burns", "1", "-", "Corrections and translations started."),
    ("rdv.burn_delta_v_mps", "m/s", "-", "Sum of the burns' PIPA-sensed |ΔV| (2-s cycles)."),
    ("rdv.bias_range_m", "m", "-", "Estimated range-channel bias b₁."),
    ("rdv.bias_azimuth_deg", "deg", "P", "Estimated azimuth bias b_A."),
    ("rdv.bias_elevation_deg", "deg", "P", "Estimated elevation bias b_E."),
    ("rdv.residual_range_m", "m", "-", "Last range residual δρ (MC-4)."),
    ("rdv.residual_range_rate_mps", "m/s", "-", "Last range-rate residual δρ̇ (TG-2)."),
    ("rdv.residual_azimuth_deg", "deg", "P", "Last azimuth residual δA."),
    ("rdv.residual_elevation_deg", "deg", "P", "Last elevation residual δE."),
    *[(f"rdv.sigma3_position_{a}_m", "m", "P", f"3σ of the estimated LEM position, platform {a.upper()}")
      for a in "xyz"],
    *[(f"rdv.sigma3_velocity_{a}_mps", "m/s", "P", f"3σ of the estimated LEM velocity, platform {a.upper()}")
      for a in "xyz"],
    *[(f"rdv.error_position_{a}_m", "m", "P",
       f"LGC position estimate (carried to the record time on its gravity) minus truth, platform {a.upper()}")
      for a in "xyz"],
    *[(f"rdv.error_velocity_{a}_mps", "m/s", "P", f"LGC velocity estimate minus truth, platform {a.upper()}")
      for a in "xyz"],
    ("rdv.lgc_range_m", "m", "-", "LEM → CSM range from the LGC's state vectors."),
    ("rdv.range_rate_mps", "m/s", "-", "True range rate ρ·ρ̇/ρ."),
    ("rdv.los_azimuth_deg", "deg", "P", "True LOS azimuth A in platform axes (MC-2)."),
    ("rdv.los_elevation_deg", "deg", "P", "True LOS elevation E in platform axes (MC-2)."),
]
