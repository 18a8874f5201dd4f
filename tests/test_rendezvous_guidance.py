"""Midcourse and terminal guidance pieces (issue 12, lgc/rendezvous.py): box 52 against the
gimbal kinematics by finite differences, the cross-product steering turning the thrust axis onto
V_G, and the Lambert correction against the Clohessy–Wiltshire two-impulse solution (written
here in NumPy) to O(ρ/r)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lemsim.lgc import rendezvous as rdv
from lemsim.pytree import replace
from lemsim.world.moon import MU_M3PS2, RADIUS_M


def _d(a):
    """d' = rot_x(φ) rot_z(ψ) rot_y(θ) in NumPy (sheet L), a = (θ, ψ, φ)."""
    th, ps, ph = a
    rx = np.array([[1, 0, 0], [0, math.cos(ph), math.sin(ph)], [0, -math.sin(ph), math.cos(ph)]])
    rz = np.array([[math.cos(ps), math.sin(ps), 0], [-math.sin(ps), math.cos(ps), 0], [0, 0, 1]])
    ry = np.array([[math.cos(th), 0, -math.sin(th)], [0, 1, 0], [math.sin(th), 0, math.cos(th)]])
    return rx @ rz @ ry


def test_box52_gimbal_rates_turn_the_body_at_the_commanded_platform_rate():
    """Moving the gimbal angles at box 52's rates for a short h turns d' by exp(−[ω_B×] h) with
    ω_B = d' Ω_P (frame-rotation convention), checked by a central difference."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        a = rng.uniform([-2.0, -1.0, -2.0], [2.0, 1.0, 2.0])
        omega_p = rng.normal(size=3) * 0.05
        rates = np.asarray(rdv.gimbal_rate_commands(jnp.asarray(omega_p), jnp.asarray(a)))
        h = 1e-6
        ddot = (_d(a + rates * h) - _d(a - rates * h)) / (2 * h)      # = −[ω_B×] d'
        w_skew = -ddot @ _d(a).T
        w_b = np.array([w_skew[2, 1], w_skew[0, 2], w_skew[1, 0]])   # [ω×]
        np.testing.assert_allclose(w_b, _d(a) @ omega_p, atol=1e-8)


def test_cross_product_steering_turns_the_thrust_axis_onto_v_g():
    """dt̂/dt = Ω × t̂ with Ω of MC-14: t̂ converges onto V̂_G; the angle falls monotonically."""
    vg = np.array([0.3, -0.8, 0.5])
    t_hat = np.array([-0.6, 0.1, 0.79])
    t_hat /= np.linalg.norm(t_hat)
    angles = []
    for _ in range(1500):
        w = np.asarray(rdv.cross_product_steering(jnp.asarray(t_hat), jnp.asarray(vg), 0.25, 3.0 * math.pi / 180))
        assert np.linalg.norm(w) <= 3.0 * math.pi / 180 + 1e-12
        t_hat = t_hat + 0.1 * np.cross(w, t_hat)
        t_hat /= np.linalg.norm(t_hat)
        angles.append(math.atan2(np.linalg.norm(np.cross(t_hat, vg)), t_hat @ vg))
    assert np.all(np.diff(angles) <= 1e-9)
    assert angles[-1] < 1e-3


def _cw(n, t):
    """Clohessy–Wiltshire Φ_rr, Φ_rv (x radial, y along track, z normal)."""
    c, s = math.cos(n * t), math.sin(n * t)
    prr = np.array([[4 - 3 * c, 0, 0], [6 * (s - n * t), 1, 0], [0, 0, c]])
    prv = np.array([[s / n, 2 * (1 - c) / n, 0], [-2 * (1 - c) / n, (4 * s - 3 * n * t) / n, 0], [0, 0, s / n]])
    return prr, prv


def _lambert_vs_cw(rho_m, t_ff):
    r0 = RADIUS_M + 111_000.0
    n = math.sqrt(MU_M3PS2 / r0 ** 3)
    csm_r = np.array([r0, 0.0, 0.0])
    csm_v = np.array([0.0, n * r0, 0.0])
    # LVLH of the CSM: x = r̂, y = along track, z = normal
    d_rho = rho_m * np.array([0.3, -1.0, 0.2]) / np.linalg.norm([0.3, -1.0, 0.2])
    d_vel_rot = np.array([0.5, 0.2, -0.1]) * rho_m / 1000.0           # relative velocity, rotating frame
    omega = np.array([0.0, 0.0, n])
    lem_r = csm_r + d_rho
    lem_v = csm_v + d_vel_rot + np.cross(omega, d_rho)
    vg, ok = rdv.lambert_vg(jnp.asarray(lem_r), jnp.asarray(lem_v), jnp.asarray(csm_r), jnp.asarray(csm_v), 0.0,
                            0.0, float(t_ff), MU_M3PS2, jnp.asarray([0.0, 0.0, 1.0]))
    assert bool(ok)
    # CW: relative position of the LEM −ρ→0 at t_ff: v_req = −Φ_rv⁻¹ Φ_rr δr (rotating frame)
    prr, prv = _cw(n, t_ff)
    v_req = -np.linalg.solve(prv, prr @ d_rho)
    dv_cw = v_req - d_vel_rot                    # a velocity change at one point: frames agree
    return np.asarray(vg), dv_cw, rho_m / r0


def test_lambert_correction_equals_the_cw_two_impulse_solution_to_order_rho_over_r():
    errs = []
    for rho in (2_000.0, 8_000.0):
        vg, dv_cw, eps = _lambert_vs_cw(rho, 1_500.0)
        rel = np.linalg.norm(vg - dv_cw) / np.linalg.norm(dv_cw)
        assert rel < 5.0 * eps, (rho, rel, eps)
        errs.append(rel)
    # the relative difference grows in proportion to ρ/r (4× the separation: ≈ 4× the error)
    assert 2.0 < errs[1] / errs[0] < 8.0


def test_engine_choice_table_thresholds():
    """TG-5 against the seed's table (L.2808–2813): its rows, largest ΔV first, are the ascent
    engine, then RCS with 4, 3 and 2 jets; the seed gives no thresholds, so they are the
    parameters (defaults 15 and 1 m/s, the 3-jet band empty; docs/equations.md TG-5)."""
    p = rdv.RendezvousParams.default()
    got = [float(rdv.engine_choice(p, jnp.asarray(dv))) for dv in (0.2, 0.99, 1.0, 14.9, 15.0, 40.0)]
    assert got == [rdv.ENGINE_RCS2, rdv.ENGINE_RCS2, rdv.ENGINE_RCS4, rdv.ENGINE_RCS4, rdv.ENGINE_APS, rdv.ENGINE_APS]
    # every row in use: thresholds 10 (APS), 4 (four jets), 2 (three jets) m/s
    p3 = replace(p, aps_min_dv_mps=jnp.asarray(10.0), rcs4_min_dv_mps=jnp.asarray(4.0),
                 rcs3_min_dv_mps=jnp.asarray(2.0))
    dvs = (0.5, 1.99, 2.0, 3.99, 4.0, 9.99, 10.0, 30.0)
    got = [float(rdv.engine_choice(p3, jnp.asarray(dv))) for dv in dvs]
    seed_rows = [(10.0, rdv.ENGINE_APS), (4.0, rdv.ENGINE_RCS4), (2.0, rdv.ENGINE_RCS3), (0.0, rdv.ENGINE_RCS2)]
    assert got == [next(e for lim, e in seed_rows if dv >= lim) for dv in dvs]


def test_rcs_burn_fires_two_three_or_four_plus_x_jets_and_cuts_off_at_v_g():
    """A thrusting RCS +X burn of each TG-5 row fires that many +X jets (the selection is the
    one the DAP's translation table calls +X), for V̄_G·t̂ / (n F/m) in the cycle that finishes it."""
    from lemsim.lgc.autopilot import DapParams
    from lemsim.vehicle.propulsion import PropulsionParams
    p = rdv.RendezvousParams.default()
    sel = DapParams.default().translation_select
    d = np.asarray(PropulsionParams.default().rcs_jet_direction)
    mass, f = 2500.0, float(p.rcs_thrust_n)
    for engine, n in ((rdv.ENGINE_RCS2, 2), (rdv.ENGINE_RCS3, 3), (rdv.ENGINE_RCS4, 4)):
        rs = replace(rdv.rendezvous_initial(), burn=jnp.asarray(rdv.BURN_THRUST), engine=jnp.asarray(engine),
                     vg_mps=jnp.asarray([0.01, 0.0, 0.0]))
        out, _, jets = rdv.dap_cycle(p, rs, jnp.zeros(3), jnp.eye(3), jnp.eye(3), jnp.asarray(mass), sel,
                                     jnp.zeros(16), jnp.asarray(0.0), 0.1)
        jets = np.asarray(jets)
        on = jets > 0
        assert on.sum() == n and np.all(d[on, 0] > 0.99), (engine, jets)
        np.testing.assert_allclose(jets[on], 0.01 * mass / (n * f), rtol=1e-12)
        assert float(out.burn) == rdv.BURN_NONE                        # V̄_G met: the burn ends


def test_two_jet_x_pair_has_no_net_torque():
    """The two +X jets of the 2-jet selection sit on opposite quads: their moments about the
    quad centre (on the X axis) cancel."""
    from lemsim.vehicle.propulsion import PropulsionParams
    pp = PropulsionParams.default()
    m = np.asarray(rdv.RendezvousParams.default().x_pair)
    pos = np.asarray(pp.rcs_jet_position_m)[m > 0.5]
    d = np.asarray(pp.rcs_jet_direction)[m > 0.5]
    assert len(pos) == 2 and np.all(d[:, 0] > 0.99)
    centre = np.array([pos[:, 0].mean(), 0.0, 0.0])
    torque = sum(np.cross(p_ - centre, d_) for p_, d_ in zip(pos, d))
    np.testing.assert_allclose(torque, 0.0, atol=1e-9)


def _at_gate(p, j, rho, closing=28.0, t_s=5_000.0):
    """guidance_cycle of a coasting terminal phase before gate ``j``, the LEM ``rho`` behind the
    CSM along track and closing at ``closing`` (the LGC's CSM state at ``t_s``), as a function of
    ``rho``."""
    r_c = RADIUS_M + 111_000.0
    v_c = math.sqrt(MU_M3PS2 / r_c)
    csm_r0, csm_v0 = jnp.asarray([r_c, 0.0, 0.0]), jnp.asarray([0.0, v_c, 0.0])
    rs0 = replace(rdv.rendezvous_initial(), stage=jnp.asarray(rdv.STAGE_TERMINAL), reduced=jnp.asarray(1.0),
                  next_correction=jnp.asarray(2.0), start_s=jnp.asarray(0.0), t_i_s=jnp.asarray(6_000.0),
                  gate=jnp.asarray(float(j)))
    v_m = csm_v0 + jnp.asarray([0.0, closing, 0.0])

    def cycle(range_m):
        r_m = csm_r0 - jnp.asarray([0.0, 1.0, 0.0]) * range_m
        return rdv.guidance_cycle(p, rs0, r_m, v_m, csm_r0, csm_v0, jnp.asarray(t_s), jnp.asarray([0.0, 0.0, 1.0]),
                                  jnp.eye(3), jnp.eye(3), jnp.zeros(3), jnp.asarray(t_s), jnp.asarray(MU_M3PS2))
    return cycle


def test_each_gate_sets_tg4s_intercept_time_at_its_desired_closing_rate():
    """TG-4: inside gate ρ_j the new T_I is t + ρ/ρ̇_D,j with gate j's own ρ̇_D (20, 10, 4 m/s by
    default); the next gate is armed and a correction begins. (The gate's rate was once read as
    ρ̇_D,j + 2 m/s: a selection summed with 1 in the unselected slots.)"""
    p = rdv.RendezvousParams.default()
    t_s = 5_000.0
    for j in range(rdv.N_GATES):
        rho = float(p.gates_m[j]) - 10.0
        out = _at_gate(p, j, rho, t_s=t_s)(jnp.asarray(rho))
        assert float(out.gate) == j + 1.0, j
        assert float(out.burn) in (rdv.BURN_ORIENT, rdv.BURN_TRANSLATE), j
        np.testing.assert_allclose(float(out.t_i_s) - t_s, rho / float(p.gate_rates_mps[j]), rtol=1e-12)


def _gate_crossing(rho0, closing=28.0, gate=8000.0, rate=20.0, cycle=2.0, phases=40_000):
    """A straight-line approach ρ(t) = ρ0 − closing·t acted on at 2-s cycles t_k = φ + k·cycle:
    the mean over the cycle's phase φ of the first cycle inside the gate and of TG-4's
    T_I = t_k + ρ(t_k)/ρ̇_D there (NumPy)."""
    phi = (np.arange(phases) + 0.5) / phases * cycle
    k = np.ceil(((rho0 - gate) / closing - phi) / cycle)
    t = phi + np.maximum(k, 0.0) * cycle
    return t.mean(), (t + (rho0 - closing * t) / rate).mean()


def test_a_gates_burn_start_and_intercept_time_move_with_the_crossing_on_average():
    """TG-4d: a gate acts at the first 2-s cycle inside it, so across a dispersion of the LGC's
    range its burn starts (and TG-4's new T_I falls), on average over where the cycle falls, later
    by the crossing's shift δt* = −δρ/ρ̇ — computed here over 40,000 phases of a straight-line
    approach at 28 m/s — where the pathwise derivative holds the cycle (δT_I = δρ/ρ̇_D). T_I is
    TG-4's in value; its derivative and that of the carried start shift (value 0) are the phases'
    mean slope; the burn's first full pulse is shortened by δt* (given twice: sim.step's
    min(on-time, dt) at its tie passes half), the next is not."""
    from lemsim.lgc.autopilot import DapParams
    p = rdv.RendezvousParams.default()
    rho, closing = 7_990.0, 28.0
    cycle = _at_gate(p, 0, rho, closing)
    out, d_out = jax.jvp(cycle, (jnp.asarray(rho),), (jnp.asarray(1.0),))
    assert float(out.gate) == 1.0 and float(out.burn) == rdv.BURN_ORIENT        # the 8,000-m gate acted
    assert float(out.onset_shift_s) == 0.0                                     # a carrier: value 0
    # the same approach from outside the gate, moved by ±h/2 (0.36 s of crossing, 1/5.6 of a cycle)
    h, start = 10.0, 8_100.0
    t_lo, ti_lo = _gate_crossing(start - 0.5 * h, closing)
    t_hi, ti_hi = _gate_crossing(start + 0.5 * h, closing)
    mean_t, mean_ti = (t_hi - t_lo) / h, (ti_hi - ti_lo) / h
    np.testing.assert_allclose(float(d_out.onset_shift_s), mean_t, rtol=2e-3)
    np.testing.assert_allclose(float(d_out.t_i_s), mean_ti, rtol=2e-3)      # the pathwise 1/20 s is 40 % more

    sel = DapParams.default().translation_select

    def pulses(range_m):
        rs = replace(cycle(range_m), burn=jnp.asarray(rdv.BURN_THRUST), engine=jnp.asarray(rdv.ENGINE_RCS4),
                     vg_mps=jnp.asarray([5.0, 0.0, 0.0]))
        rs1, _, jets1 = rdv.dap_cycle(p, rs, jnp.zeros(3), jnp.eye(3), jnp.eye(3), jnp.asarray(2500.0), sel,
                                      jnp.zeros(16), jnp.asarray(0.0), 0.1)
        _, _, jets2 = rdv.dap_cycle(p, rs1, jnp.zeros(3), jnp.eye(3), jnp.eye(3), jnp.asarray(2500.0), sel,
                                    jnp.zeros(16), jnp.asarray(0.0), 0.1)
        return jets1, jets2

    (j1, j2), (dj1, dj2) = jax.jvp(pulses, (jnp.asarray(rho),), (jnp.asarray(1.0),))
    j1, j2, dj1, dj2 = (np.asarray(x) for x in (j1, j2, dj1, dj2))
    on = j1 > 0.0
    assert on.sum() == 4 and np.all(j1[on] == 0.1) and np.all(j2[on] == 0.1)        # full pulses
    np.testing.assert_allclose(dj1[on], -2.0 * mean_t, rtol=2e-3)
    assert np.all(dj1[~on] == 0.0) and np.all(dj2 == 0.0)


def test_the_terminal_filter_applies_its_held_biases_and_estimates_them_no_more():
    """TG-1, TG-3: reduced, the filter keeps the biases "held constant at their value at terminal
    initiation" — still taken out of the readings, no longer estimated. A reading with +20 m of
    range bias, read with that bias held, leaves the residuals 0 and the state where it is; with
    0 held, the range residual is the 20 m and the update moves the state along the line of sight.
    (The reading is formed here from the radar's pointing angles of the true line of sight.)"""
    from lemsim.lgc import estimator as est
    from lemsim.lgc.hardware import RrLgcReading
    from lemsim.sensors.rendezvous_radar import pointing_angles

    p = rdv.RendezvousParams.default()
    r = jnp.array([1.80e6, 0.2e6, 0.0])
    v = jnp.array([-180.0, 1620.0, 0.0])
    cr, cv = r + jnp.array([3000.0, 4000.0, 500.0]), v + jnp.array([-3.0, -5.0, 0.2])
    rho = cr - r
    rng = float(jnp.linalg.norm(rho))
    shaft, trunnion = pointing_angles(rho)             # body = platform = M axes here
    reading = RrLgcReading(range_m=jnp.asarray(rng + 20.0), range_rate_mps=jnp.asarray(float(rho @ (cv - v)) / rng),
                           shaft_rad=shaft, trunnion_rad=trunnion, data_good=jnp.asarray(1.0), fresh=jnp.asarray(1.0))
    eye = jnp.eye(3)
    cov = jnp.diag(jnp.array([1e4] * 3 + [1.0] * 3 + [0.0] * 3))      # reduced: no bias covariance
    out = {}
    for held in (20.0, 0.0):
        x = jnp.concatenate([r, v, jnp.array([held, 0.0, 0.0])])
        rs = replace(rdv.rendezvous_initial(), stage=jnp.asarray(2.0), reduced=jnp.asarray(1.0),
                     last_obs_s=jnp.asarray(0.0), est=est.EstimatorState(x=x, cov=cov))
        new, r_new, _ = rdv.observe(p, rs, r, v, cr, cv, eye, eye, reading, 60.0)
        out[held] = (np.asarray(new.residuals), np.asarray(r_new - r), np.asarray(new.est.x[6:]))
    res, dr, bias = out[20.0]
    np.testing.assert_allclose(res, 0.0, atol=1e-6)
    np.testing.assert_allclose(dr, 0.0, atol=1e-6)
    np.testing.assert_array_equal(bias, [20.0, 0.0, 0.0])            # held, not estimated
    res, dr, bias = out[0.0]
    assert res[0] == pytest.approx(20.0, abs=1e-6)
    los = np.asarray(rho) / rng
    assert np.linalg.norm(dr) > 1.0 and abs(dr @ los) / np.linalg.norm(dr) > 0.99   # moved along the LOS
    assert float(dr @ los) < 0.0                                      # away from the CSM: range read long
    np.testing.assert_array_equal(bias, [0.0, 0.0, 0.0])


def test_an_unused_inf_gate_never_fires():
    """TG-4's gates "inf: unused": with the third gate inf, the LEM closing inside 1,000 m and
    down to 500 m (above the braking range) passes no gate and starts no burn (``range <= inf``
    was always true: the gate fired with T_I = t and at 500 m commanded a 1,133 m/s APS burn)."""
    p = replace(rdv.RendezvousParams.default(), gates_m=jnp.array([8000.0, 3000.0, jnp.inf]),
                gate_rates_mps=jnp.array([20.0, 10.0, jnp.inf]))
    r_c = RADIUS_M + 111_000.0
    csm_r0, csm_v0 = jnp.asarray([r_c, 0.0, 0.0]), jnp.asarray([0.0, math.sqrt(MU_M3PS2 / r_c), 0.0])
    t_s = 5000.0
    for rho in (2500.0, 500.0):
        rs0 = replace(rdv.rendezvous_initial(), stage=jnp.asarray(rdv.STAGE_TERMINAL), reduced=jnp.asarray(1.0),
                      next_correction=jnp.asarray(2.0), start_s=jnp.asarray(0.0), t_i_s=jnp.asarray(6000.0),
                      gate=jnp.asarray(2.0))
        out = rdv.guidance_cycle(p, rs0, csm_r0 - jnp.asarray([0.0, rho, 0.0]), csm_v0 + jnp.asarray([0.0, 5.0, 0.0]),
                                 csm_r0, csm_v0, jnp.asarray(t_s), jnp.asarray([0.0, 0.0, 1.0]), jnp.eye(3),
                                 jnp.eye(3), jnp.zeros(3), jnp.asarray(t_s), jnp.asarray(MU_M3PS2))
        assert float(out.gate) == 2.0 and float(out.burn) == 0.0, rho
        assert float(out.t_i_s) == 6000.0, rho
