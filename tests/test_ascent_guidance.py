"""Powered-ascent guidance pieces of sheet N (N-41 … N-51): lemsim.lgc.ascent.

Oracles: the closed-form root of the rocket equation, numerical integrals (scipy quad and
solve_ivp) of the rocket's acceleration and velocity, an ideal rocket's exact PIPA increments
and the lemsim PIPA model's 1 cm/s quantisation, the double-integrator closed form of the
linear-in-T_GO law, and a simulated APS tail-off.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from lemsim.lgc import ascent
from lemsim.pgns.accelerometer import AccelParams, PipaState, pipa_step

VE = 3050.0        # m/s, APS-like exhaust velocity
TAU = 952.0        # s, ascent-stage m0/ṁ at lift-off


# --- N-41, N-48, N-49 --------------------------------------------------------------------------------

@pytest.mark.parametrize("guess_frac", [0.0, 0.3, 0.98, 2.0])
def test_tgo_newton_equals_closed_form_for_constant_vg(guess_frac):
    vg = np.array([0.0, 1.0, 150.0, 900.0, 1850.0, 4000.0])
    guess = guess_frac * TAU * np.ones_like(vg)
    tgo, conv = ascent.tgo_rocket_equation(vg, VE, TAU, guess)
    exact = TAU * (1.0 - np.exp(-vg / VE))
    np.testing.assert_allclose(np.asarray(tgo), exact, rtol=1e-12, atol=1e-9)
    assert np.all(np.asarray(conv) == 1.0)
    # the implicit-function derivative dT/dV_G = (τ − T)/V_e = τ e^{−V_G/V_e}/V_e
    d = jax.vmap(jax.grad(lambda v, g: ascent.tgo_rocket_equation(v, VE, TAU, g)[0]))(jnp.asarray(vg), jnp.asarray(guess))
    np.testing.assert_allclose(np.asarray(d), TAU * np.exp(-vg / VE) / VE, rtol=1e-10)


def test_velocity_gained_and_zero_g_distance_against_numerical_integrals():
    for t in (1.0, 120.0, 434.9, 800.0):
        dv_num = quad(lambda x: VE / (TAU - x), 0.0, t, epsabs=0, epsrel=1e-13)[0]
        assert abs(float(ascent.rocket_delta_v(t, VE, TAU)) / dv_num - 1) < 1e-12
        # Δs: integrate the rocket's velocity, ẋ = v, v̇ = V_e/(τ − t), from rest
        sol = solve_ivp(lambda x, y: [y[1], VE / (TAU - x)], (0.0, t), [0.0, 0.0], method="DOP853",
                        rtol=1e-13, atol=1e-12)
        ds_num = sol.y[0, -1]
        assert abs(float(ascent.zero_g_distance(t, VE, TAU)) / ds_num - 1) < 1e-10


# --- N-43 ------------------------------------------------------------------------------------------------

def _ideal_samples(t0, t1, h, tau0):
    edges = np.arange(t0, t1 + 1e-9, h)
    dv = VE * np.log((tau0 - edges[:-1]) / (tau0 - edges[1:]))
    return 0.5 * (edges[1:] + edges[:-1]), np.diff(edges), dv


@pytest.mark.parametrize("t0,t1,h", [(10.0, 40.0, 1.0), (200.0, 260.0, 2.0), (380.0, 430.0, 1.0)])
def test_fit_recovers_ideal_rocket(t0, t1, h):
    tmid, dts, dv = _ideal_samples(t0, t1, h, TAU)
    # padded fixed-size buffer: empty slots weigh 0
    pad = 8
    tmid = np.concatenate([tmid, np.zeros(pad)])
    dts = np.concatenate([dts, np.ones(pad)])
    dv = np.concatenate([dv, np.full(pad, 5.0)])
    w = np.concatenate([np.ones(len(tmid) - pad), np.zeros(pad)])
    fit = ascent.fit_exhaust_velocity_and_tau(tmid, dts, dv, w, t1)
    assert float(fit.ok) == 1.0
    assert abs(float(fit.ve_mps) / VE - 1) < 1e-9
    assert abs(float(fit.tau_s) / (TAU - t1) - 1) < 1e-9
    assert abs(float(fit.thrust_accel_mps2) / (VE / (TAU - t1)) - 1) < 1e-9
    # the seed's single pass: the mean-acceleration bias (ΔV/V_e)²/12 is left, still ≤ 1e-5
    one = ascent.fit_exhaust_velocity_and_tau(tmid, dts, dv, w, t1, passes=1)
    assert abs(float(one.ve_mps) / VE - 1) < 1e-5
    assert abs(float(one.tau_s) / (TAU - t1) - 1) < 1e-5


def test_fit_from_quantised_pipa_counts_within_one_percent():
    ap = AccelParams.default()
    dt = 0.05

    def step(s, t):
        a = jnp.array([VE / (TAU - (t + dt)), 0.0, 0.0])
        s = pipa_step(ap, s, a, jnp.zeros(3), dt, 0.0)
        return s, s.counts[0]

    ts = jnp.arange(int(440.0 / dt)) * dt
    _, counts = jax.lax.scan(step, PipaState.zero(jnp.array([VE / TAU, 0.0, 0.0])), ts)
    counts = np.asarray(counts)
    t_end = np.asarray(ts) + dt
    every = int(round(2.0 / dt))                                  # the LGC reads the counters every 2 s
    idx = np.arange(every - 1, len(t_end), every)
    tc, cc = t_end[idx], counts[idx]
    dv = np.diff(cc) * float(ap.pulse_mps)
    assert np.all(np.abs(np.diff(cc) - np.round(np.diff(cc))) == 0)   # whole pulses
    tmid, dts = 0.5 * (tc[1:] + tc[:-1]), np.diff(tc)
    for start in (10.0, 100.0, 200.0, 300.0, 370.0):
        w = ((tmid > start) & (tmid < start + 60.0)).astype(float)
        fit = ascent.fit_exhaust_velocity_and_tau(tmid, dts, dv, w, start + 60.0)
        assert abs(float(fit.ve_mps) / VE - 1) <= 0.01, start
        assert abs(float(fit.tau_s) / (TAU - start - 60.0) - 1) <= 0.01, start


def test_fit_flags_degenerate_data():
    t = np.array([5.0, 5.0, 0.0])
    fit = ascent.fit_exhaust_velocity_and_tau(t, np.ones(3), np.array([3.0, 3.0, 0.0]), np.array([1.0, 1.0, 0.0]), 6.0)
    assert float(fit.ok) == 0.0 and np.isfinite(float(fit.ve_mps))
    # a decelerating (rising c) series is not a rocket
    fit = ascent.fit_exhaust_velocity_and_tau(np.array([1.0, 2.0, 3.0]), np.ones(3), np.array([3.0, 2.9, 2.8]),
                                             np.ones(3), 3.0)
    assert float(fit.ok) == 0.0
    # an ideal rocket's samples read 10 s past its burn-out: τ < 0 is no fit (nor a thrust acceleration)
    tmid, dts, dv = _ideal_samples(100.0, 160.0, 2.0, TAU)
    fit = ascent.fit_exhaust_velocity_and_tau(tmid, dts, dv, np.ones(len(tmid)), TAU + 10.0)
    assert float(fit.ok) == 0.0 and float(fit.thrust_accel_mps2) == 0.0 and float(fit.tau_s) == 0.0


# --- N-44 … N-46, N-50 ------------------------------------------------------------------------------

def test_lvlh_matrix_rows_and_inverse():
    rng = np.random.default_rng(4)
    for _ in range(5):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        u = np.cross(n, rng.normal(size=3))
        u /= np.linalg.norm(u)
        r = 1.75e6 * u                                          # in the plane
        b = np.asarray(ascent.lvlh_from_platform(r, n))
        np.testing.assert_allclose(b @ b.T, np.eye(3), atol=1e-15)
        np.testing.assert_allclose(b[0], u, atol=1e-15)
        np.testing.assert_allclose(b[1], np.cross(n, u), atol=1e-15)
        np.testing.assert_allclose(b[2], n, atol=1e-15)
        assert np.linalg.det(b) > 0
        a = rng.normal(size=3)
        np.testing.assert_allclose(np.asarray(ascent.lvlh_to_platform(b, a)), b.T @ a, atol=1e-15)
        # off the plane: still orthonormal, x up, y horizontal and normal to n
        r_off = r + 3e3 * n
        b = np.asarray(ascent.lvlh_from_platform(r_off, n))
        np.testing.assert_allclose(b @ b.T, np.eye(3), atol=1e-15)
        assert abs(b[1] @ n) < 1e-15 and abs(b[1] @ r_off) < 1e-9


def test_lvlh_command_is_the_linear_law_that_meets_the_targets():
    r, rdot, r_d, rdot_d = 1.74e6, 15.0, 1.7565e6, 9.9
    z, zdot = 1200.0, -3.0
    T, at, g_eff = 300.0, 4.8, 1.2
    a, c_const, c_tgo = ascent.lvlh_acceleration_command(r, rdot, r_d, rdot_d, z, zdot, g_eff, at, T)
    a, c_const, c_tgo = map(np.asarray, (a, c_const, c_tgo))
    # held coefficients: the net acceleration C + C' (T − τ) integrated over τ ∈ [0, T]
    for x, xd, xt, xdt, i in ((r, rdot, r_d, rdot_d, 0), (z, zdot, 0.0, 0.0, 1)):
        c1, c2 = c_const[i], c_tgo[i]
        v_end = xd + c1 * T + c2 * T ** 2 / 2
        x_end = x + xd * T + c1 * T ** 2 / 2 + c2 * T ** 3 / 3
        assert abs(x_end - xt) < 1e-6 and abs(v_end - xdt) < 1e-9
    assert abs(a[0] - (g_eff + c_const[0] + c_tgo[0] * T)) < 1e-12
    assert abs(a[2] - (c_const[1] + c_tgo[1] * T)) < 1e-12
    assert abs(np.linalg.norm(a) - at) < 1e-12 and a[1] > 0
    # more than the engine gives on the constrained axes: scaled to A_T, nothing downrange
    a, _, _ = ascent.lvlh_acceleration_command(r, -40.0, r_d, rdot_d, z, zdot, g_eff, 1.0, 30.0)
    a = np.asarray(a)
    assert abs(np.linalg.norm(a) - 1.0) < 1e-12 and a[1] == 0.0


def test_effective_gravity_closed_form():
    mu, r = 4.902778e12, 1.76e6
    vh, vr = 1500.0, 20.0
    pos = np.array([0.0, r, 0.0])
    vel = np.array([vh, vr, 0.0])
    assert abs(float(ascent.effective_gravity(pos, vel, mu)) - (mu / r ** 2 - vh ** 2 / r)) < 1e-12
    # circular speed: zero effective gravity
    vc = math.sqrt(mu / r)
    assert abs(float(ascent.effective_gravity(pos, np.array([vc, 0.0, 0.0]), mu))) < 1e-12


# --- N-47, N-51 --------------------------------------------------------------------------------------

def test_shutdown_with_tail_off_compensation_meets_the_velocity():
    """An APS whose thrust decays as e^{−t/τ_d} after the cut-off signal adds ΔV_tail ≈ A_T τ_d;
    cutting off at T_GO ≤ T_E = ΔV_tail/A_T gives the velocity to be gained to second order."""
    vg_target, m0, mdot = 1800.0, 4900.0, 5.15
    f0 = VE * mdot
    tau_d = 0.35

    @jax.jit
    def cycle(v, m, tail_dv_per_at):
        at = f0 / m
        tgo, _ = ascent.tgo_rocket_equation(vg_target - v, VE, m / mdot, 10.0)
        t_e = ascent.tail_off_time(at * tail_dv_per_at, at)
        return tgo, t_e, ascent.shutdown(tgo, t_e)

    def fly(compensate):
        v, m = 0.0, m0
        while True:
            tgo, t_e, off = cycle(v, m, tau_d if compensate else 0.0)
            if float(off) == 1.0:
                break
            # 2 s guidance cycles; in the last one the cut-off is timed to T_GO = T_E
            step = max(min(2.0, float(tgo) - float(t_e)), 1e-9)
            v += -VE * math.log1p(-mdot * step / m)               # exact over the step
            m -= mdot * step
        # tail-off: F = f0 e^{−s/τ_d}, ṁ = F/V_e
        sol = solve_ivp(lambda s, y: [f0 * math.exp(-s / tau_d) / y[1], -f0 * math.exp(-s / tau_d) / VE],
                        (0.0, 20 * tau_d), [v, m], rtol=1e-12, atol=1e-9)
        return sol.y[0, -1]

    assert abs(fly(True) - vg_target) < 0.01
    assert abs(fly(False) - vg_target) > 1.0


# --- N-42, N-PA2 -------------------------------------------------------------------------------------

def test_free_flight_time_and_velocity_to_be_gained():
    assert float(ascent.free_flight_time(3900.0, 120.0, 300.0)) == 3480.0
    # a coasting vehicle that already follows the required velocity needs nothing: V_req = v + ḡ T
    v, g, T = np.array([1200.0, 30.0, -2.0]), np.array([-1.6, 0.1, 0.0]), 250.0
    np.testing.assert_allclose(np.asarray(ascent.velocity_to_be_gained(v + g * T, v, g, T)), 0.0, atol=1e-12)
    vg = np.asarray(ascent.velocity_to_be_gained(np.array([1700.0, 0.0, 0.0]), v, g, T))
    np.testing.assert_allclose(vg, np.array([1700.0, 0.0, 0.0]) - v - g * T, atol=1e-12)


def test_the_fit_takes_its_samples_cycle_length():
    """N-43 in the guidance: each sample is the ΔV of one LGC cycle of round(2 s/dt)·dt — 1.875 s
    at a 1.6-Hz base rate. Sampled by ``ascent_fit_sample`` over such cycles of an ideal rocket,
    the cycle's V_e, τ and A_T are the rocket's (read as 2-s samples they were 6 % off)."""
    p = ascent.AscentParams.default()
    h = 1.875
    st = ascent.ascent_initial()
    st = dataclasses.replace(st, phase=jnp.asarray(float(ascent.ASC_STEERING)), rise_end_s=jnp.asarray(0.0))
    t_now = 100.0
    for k in range(30):
        t = 40.0 + (k + 1) * h
        dv = VE * math.log((TAU - (t - h)) / (TAU - t))
        st = ascent.ascent_fit_sample(st, jnp.asarray(t), jnp.asarray(dv), h, jnp.asarray(1.0))
        t_now = t
    ve, tau, a_t, use = ascent._rocket_now(p, st, 2700.0, jnp.asarray(t_now), h)
    assert float(use) == 1.0
    assert float(ve) == pytest.approx(VE, rel=1e-9)
    assert float(tau) == pytest.approx(TAU - t_now, rel=1e-9)
    assert float(a_t) == pytest.approx(VE / (TAU - t_now), rel=1e-9)
