"""Tests of the sheet-M descent guidance (src/lemsim/lgc/descent.py).

Each check compares against something the code under test does not compute: an RK4 integrator
and the analytic linear-acceleration solution written here (coefficients from a numpy linear
solve), a numpy bisection, plane trigonometry, kinematics of constant deceleration.
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import lemsim  # noqa: F401  (float64)
from lemsim import units
from lemsim.frames import rot_x, rot_y
from lemsim.lgc import descent as D
from lemsim.lgc import mixing as MX
from lemsim.pytree import replace

R0 = 1_738_000.0
SITE = np.array([R0, 0.0, 0.0])
DOWN = np.array([0.0, 0.0, 1.0])
G_FLAT = np.array([-1.62, 0.0, 0.0])
ZERO = np.zeros(3)

cycle = jax.jit(D.guidance_cycle)
coeffs_jit = jax.jit(D.guidance_coefficients)
init_jit = jax.jit(D.initialize_guidance)


def nav(r, v, g=G_FLAT, m=10_000.0):
    return D.NavInput(position_m=jnp.asarray(r), velocity_mps=jnp.asarray(v),
                      gravity_mps2=jnp.asarray(g), altitude_m=jnp.asarray(r[0] - R0),
                      altitude_rate_mps=jnp.asarray(v[0]), mass_kg=jnp.asarray(m))


def flat_targets(p1_pos=(1500.0, 0.0, -6000.0), p1_vel=(-30.0, 0.0, 100.0)):
    t = D.default_descent_targets()
    return replace(t, phase1=replace(t.phase1, position_m=jnp.array(p1_pos),
                                     velocity_mps=jnp.array(p1_vel)))


def rk4(r, v, acc, t0, t1, n):
    """Classical RK4 for r' = v, v' = acc(t, r, v), n steps from t0 to t1 (numpy)."""
    h = (t1 - t0) / n
    t = t0
    for _ in range(n):
        k1r, k1v = v, acc(t, r, v)
        k2r, k2v = v + 0.5 * h * k1v, acc(t + 0.5 * h, r + 0.5 * h * k1r, v + 0.5 * h * k1v)
        k3r, k3v = v + 0.5 * h * k2v, acc(t + 0.5 * h, r + 0.5 * h * k2r, v + 0.5 * h * k2v)
        k4r, k4v = v + h * k3v, acc(t + h, r + h * k3r, v + h * k3v)
        r = r + h / 6 * (k1r + 2 * k2r + 2 * k3r + k4r)
        v = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        t += h
    return r, v


def analytic_linear(r0, v0, rd, vd, T):
    """Independent: C (constant) and C' (per unit T_GO) from the 2×2 end conditions, and the
    closed-form trajectory r(t) = r0 + v0 t + (C + C'T) t²/2 − C' t³/6."""
    m = np.array([[T, T * T / 2], [T * T / 2, T ** 3 / 3]])
    c = np.linalg.solve(m, np.stack([vd - v0, rd - r0 - v0 * T]))       # rows: C, C'
    c0, c1 = c[0], c[1]

    def traj(t):
        return (r0 + v0 * t + (c0 + c1 * T) * t * t / 2 - c1 * t ** 3 / 6,
                v0 + (c0 + c1 * T) * t - c1 * t * t / 2)
    return c0, c1, traj


def fly_cycles(targets, r, v, tgo0, t_end, steps_per_s=50):
    """Fly guidance in constant gravity, no thrust limits, guidance every 2 s; between cycles
    a_T = −g + C + C'(T_GO − τ) with the held coefficients (the law evaluated continuously).
    Records the state whenever a phase's T_GO passes 0 inside a cycle."""
    st0 = init_jit(targets, nav(r, v), SITE, DOWN, ZERO, tgo0_s=tgo0)
    state, ends, history = st0, {}, [(0.0, r.copy(), v.copy())]
    t = 0.0
    while t < t_end - 1e-9:
        c0 = np.asarray(state.coeffs.c_const)
        c1 = np.asarray(state.coeffs.c_tgo)
        tgo = float(state.tgo_s)
        phase = float(state.phase)

        def acc(tau, rr, vv, c0=c0, c1=c1, tgo=tgo):
            a_t = -G_FLAT + c0 + c1 * max(tgo - (tau - t), 0.0)
            return a_t + G_FLAT

        cuts = [t]
        if 0.0 < tgo < 2.0:
            cuts.append(t + tgo)
        cuts.append(t + 2.0)
        for a, b in zip(cuts[:-1], cuts[1:]):
            n = max(1, int(round((b - a) * steps_per_s)))
            r, v = rk4(r, v, acc, a, b, n)
            if b != cuts[-1]:
                ends[phase] = (b, r.copy(), v.copy())
        t += 2.0
        state, out = cycle(targets, state, nav(r, v), 2.0)
        history.append((t, r.copy(), v.copy()))
    return ends, history, state


def test_linear_law_reaches_end_states_with_2s_cycles():
    targets = flat_targets()
    r0 = SITE + np.array([3000.0, 200.0, -20000.0])
    v0 = np.array([-20.0, 5.0, 300.0])
    tgo0 = 150.3
    t2 = float(targets.tgo2_s)
    ends, history, _ = fly_cycles(targets, r0, v0, tgo0, t_end=154.0 + t2)
    rd1 = SITE + np.asarray(targets.phase1.position_m)
    vd1 = np.asarray(targets.phase1.velocity_mps)
    t_end1, r_end1, v_end1 = ends[1.0]
    assert t_end1 == pytest.approx(tgo0)
    assert np.linalg.norm(r_end1 - rd1) <= 1.0
    assert np.linalg.norm(v_end1 - vd1) <= 0.01
    # the flown path is the analytic linear-acceleration solution
    _, _, traj = analytic_linear(r0, v0, rd1, vd1, tgo0)
    for tk, rk, vk in history:
        if tk <= tgo0:
            ra, va = traj(tk)
            assert np.linalg.norm(rk - ra) < 1e-3 and np.linalg.norm(vk - va) < 1e-5
    # phase 2 starts at the first cycle after T_GO = 0 with T*_GO and reaches the hover conditions
    t_end2, r_end2, v_end2 = ends[2.0]
    assert t_end2 == pytest.approx(152.0 + t2)
    rd2 = SITE + np.asarray(targets.phase2.position_m)
    vd2 = np.asarray(targets.phase2.velocity_mps)
    assert np.linalg.norm(r_end2 - rd2) <= 1.0
    assert np.linalg.norm(v_end2 - vd2) <= 0.01


def test_linear_law_reaches_end_state_recomputed_continuously():
    """C_i recomputed at every integrator stage from the present state (held below (T_GO)min)."""
    rd = SITE + np.array([500.0, 30.0, -2000.0])
    vd = np.array([-5.0, 0.0, 20.0])
    r, v = SITE + np.array([2500.0, -300.0, -9000.0]), np.array([-40.0, 10.0, 180.0])
    T0, tmin = 60.0, 4.0
    held = {}

    def acc(t, rr, vv):
        tgo = T0 - t
        if tgo >= tmin or not held:
            c = coeffs_jit(jnp.asarray(rr), jnp.asarray(vv), jnp.asarray(rd), jnp.asarray(vd), tgo)
            if tgo >= tmin:
                held["c"] = (np.asarray(c.c_const), np.asarray(c.c_tgo))
        c0, c1 = held["c"]
        return c0 + c1 * max(tgo, 0.0)     # net acceleration (thrust −g cancels gravity)

    r, v = rk4(r, v, acc, 0.0, T0, 1200)
    assert np.linalg.norm(r - rd) <= 1.0
    assert np.linalg.norm(v - vd) <= 0.01


def np_margin(T, r, v, rd, vd, g, amax):
    """Independent δ(T): start thrust acceleration from the numpy 2×2 solve."""
    c0, c1, _ = analytic_linear(r, v, rd, vd, T)
    return np.linalg.norm(-g + c0 + c1 * T) / amax - 1.0


def np_bisect(f, a, b, n=200):
    fa = f(a)
    for _ in range(n):
        m = 0.5 * (a + b)
        fm = f(m)
        if np.sign(fm) == np.sign(fa):
            a, fa = m, fm
        else:
            b = m
    return 0.5 * (a + b)


def np_seed_scan(f, guess, step, n):
    """The documented scan rule: from the guess step down while δ(guess) ≥ 0 (the seed's
    "until δ_n ≥ 0 and δ_{n+1} ≤ 0"), up when δ(guess) < 0, the other way when that finds no
    sign change. Returns the first bracket (a, b), a nearer the guess."""
    dirs = (-1.0, 1.0) if f(guess) >= 0 else (1.0, -1.0)
    for d in dirs:
        for k in range(n - 1):
            a, b = max(guess + d * k * step, 1.0), max(guess + d * (k + 1) * step, 1.0)
            if np.sign(f(a)) != np.sign(f(b)) or f(a) == 0:
                return a, b
    raise AssertionError("no bracket")


def pdi_like_case(ang_deg=15.9):
    from lemsim.world import moon
    ang = ang_deg * units.DEG
    rr, vv = moon.RADIUS_M + 49_971 * units.FT, 5_559.7 * units.FT
    r = np.array([rr * math.cos(ang), 0.0, -rr * math.sin(ang)])
    v = vv * np.array([math.sin(ang), 0.0, math.cos(ang)])
    g = -moon.MU_M3PS2 * r / np.linalg.norm(r) ** 3
    return r, v, g, np.array([moon.RADIUS_M, 0.0, 0.0])


@pytest.mark.parametrize("ang", [15.0, 15.9, 17.0])
def test_regula_falsi_equals_bisection_pdi(ang):
    targets = D.default_descent_targets()
    r, v, g, site = pdi_like_case(ang)
    m = 15_100.0
    amax = float(targets.phase1.thrust_max_n) / m
    rd = site + np.asarray(targets.phase1.position_m)
    vd = np.asarray(targets.phase1.velocity_mps)
    nv = D.NavInput(jnp.asarray(r), jnp.asarray(v), jnp.asarray(g), jnp.asarray(0.0),
                    jnp.asarray(0.0), jnp.asarray(m))
    st0 = init_jit(targets, nv, site, DOWN, ZERO)
    f = lambda T: np_margin(T, r, v, rd, vd, g, amax)  # noqa: E731
    a, b = np_seed_scan(f, 450.0, 10.0, 100)
    root = np_bisect(f, min(a, b), max(a, b))
    assert float(st0.tgo_converged) == 1.0
    assert float(st0.tgo0_s) == pytest.approx(root, abs=1e-6)


@jax.jit
def _margin_pdi(T, targets, st0, r, v, g, amax):
    return D.tgo_margin(T, r, v, lambda TT: D.phase_target_g(targets.phase1, st0, TT), g, amax)


@partial(jax.jit, static_argnums=0)
def _rf_pdi(n_refine, targets, st0, r, v, g, amax):
    def margin(T):
        return D.tgo_margin(T, r, v, lambda TT: D.phase_target_g(targets.phase1, st0, TT), g, amax)
    return D.regula_falsi_tgo(margin, 450.0, 10.0, 100, n_refine)


@pytest.mark.parametrize("ang", [13.0, 15.9])
def test_regula_falsi_single_step_is_the_seed_interpolation_and_moving_site(ang):
    """n_refine = 1 gives the seed's (T_GO)_n − ΔT δ_n/(δ_n − δ_{n+1}); with the Moon turning
    the target, the root equals a bisection on the very same δ function."""
    targets = D.default_descent_targets()
    r, v, g, site = pdi_like_case(ang)
    m = 15_100.0
    amax = float(targets.phase1.thrust_max_n) / m
    omega = np.array([0.0, 2.6617e-6, 0.0])
    st0 = init_jit(targets, nav(r, v, g), site, DOWN, omega, tgo0_s=1.0)
    args = (targets, st0, jnp.asarray(r), jnp.asarray(v), jnp.asarray(g), amax)
    f = lambda T: float(_margin_pdi(T, *args))  # noqa: E731
    a, b = np_seed_scan(f, 450.0, 10.0, 100)
    assert (f(450.0) >= 0) == (ang == 13.0)   # 13°: the seed's downward scan; 15.9°: upward
    seed_step = a - (b - a) * f(a) / (f(b) - f(a))   # = (T_GO)_n − ΔT δ_n/(δ_n − δ_{n+1})
    one, _ = _rf_pdi(1, *args)
    assert float(one) == pytest.approx(seed_step, abs=1e-9)
    full, conv = _rf_pdi(40, *args)
    assert float(conv) == 1.0
    assert float(full) == pytest.approx(np_bisect(f, min(a, b), max(a, b)), abs=1e-6)
    # the moving site matters: the root differs from the fixed-site one
    st_fixed = replace(st0, omega_moon_g=jnp.zeros(3))
    full_fixed, _ = _rf_pdi(40, targets, st_fixed, *args[2:])
    assert abs(float(full_fixed) - float(full)) > 1e-3


@jax.jit
def _rf_flat(r, v, rd, vd, amax, guess):
    def margin(T):
        return D.tgo_margin(T, r, v, lambda TT: (rd, vd), jnp.asarray(G_FLAT), amax)
    return D.regula_falsi_tgo(margin, guess, 10.0, 100, 40)


@settings(max_examples=15, deadline=None)
@given(st.floats(1500.0, 4000.0), st.floats(-500.0, 500.0), st.floats(-40000.0, -15000.0),
       st.floats(150.0, 400.0), st.floats(3.0, 6.0))
def test_regula_falsi_random_flat_cases(x, y, z, vz, amax):
    """Flat gravity, braking cases below the seed's guess: upward scan generalisation included."""
    r = SITE + np.array([x, y, z])
    v = np.array([0.0, 0.0, vz])
    rd = SITE + np.array([600.0, 0.0, -3000.0])
    vd = np.array([-10.0, 0.0, 40.0])
    f = lambda T: np_margin(T, r, v, rd, vd, G_FLAT, amax)  # noqa: E731
    grid = np.arange(1.0, 2000.0, 1.0)
    vals = np.array([f(T) for T in grid])
    s = np.sign(vals)
    idx = np.nonzero(s[:-1] != s[1:])[0]
    # the largest-T crossing is the braking root the seed's downward scan from a high guess finds
    k = idx[-1]
    root = np_bisect(f, grid[k], grid[k + 1])
    guess = root + 5.0 + 40.0 * (amax - 3.0)          # above the root: downward scan
    tgo, conv = _rf_flat(jnp.asarray(r), jnp.asarray(v), jnp.asarray(rd), jnp.asarray(vd), amax, guess)
    assert float(conv) == 1.0
    assert float(tgo) == pytest.approx(root, abs=1e-6)


def test_vmap_over_targets_equals_one_by_one():
    base = flat_targets()
    r = SITE + np.array([3000.0, 200.0, -20000.0])
    v = np.array([-20.0, 5.0, 300.0])
    pos = [(1500.0, 0.0, -6000.0), (1700.0, 50.0, -7000.0), (1300.0, -80.0, -5000.0), (2000.0, 0.0, -8000.0)]
    tmins = [10.0, 12.0, 8.0, 20.0]
    items = [replace(base, phase1=replace(base.phase1, position_m=jnp.array(p), tgo_min_s=jnp.asarray(tm)))
             for p, tm in zip(pos, tmins)]
    batch = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *items)
    nv = nav(r, v, m=12_000.0)

    @jax.jit
    @jax.vmap
    def run(tg):
        s = D.initialize_guidance(tg, nv, SITE, DOWN, ZERO)
        s, o = D.guidance_cycle(tg, s, nv, 2.0)
        return s.tgo0_s, o.thrust_accel_cmd_mps2, o.throttle, o.attitude_cmd_rad

    vm = run(batch)
    assert np.all(np.asarray(vm[0]) > 0)
    for i, tg in enumerate(items):       # one by one with the module's jitted functions
        s = init_jit(tg, nv, SITE, DOWN, ZERO)
        s, o = cycle(tg, s, nv, 2.0)
        one = (s.tgo0_s, o.thrust_accel_cmd_mps2, o.throttle, o.attitude_cmd_rad)
        for a, b in zip(vm, one):
            np.testing.assert_allclose(np.asarray(a)[i], np.asarray(b), rtol=1e-12, atol=1e-12)


def test_jacfwd_through_cycle_matches_finite_differences():
    targets = flat_targets()
    r = SITE + np.array([3000.0, 200.0, -20000.0])
    v = np.array([-20.0, 5.0, 300.0])
    st0 = init_jit(targets, nav(r, v), SITE, DOWN, ZERO)
    rr, vv, g, site = pdi_like_case(15.9)
    tg = D.default_descent_targets()

    def f(dx):
        _, o = D.guidance_cycle(targets, st0, nav(jnp.asarray(r) + dx, jnp.asarray(v)), 2.0)
        return o.thrust_accel_cmd_mps2

    def t0(dv):   # through the regula falsi of the initialisation
        n = nav(jnp.asarray(rr), jnp.asarray(vv) + dv, g=jnp.asarray(g), m=15_100.0)
        return D.initialize_guidance(tg, n, site, DOWN, ZERO).tgo0_s

    jac = np.asarray(jax.jit(jax.jacfwd(f))(jnp.zeros(3)))
    jt = np.asarray(jax.jit(jax.jacfwd(t0))(jnp.zeros(3)))
    assert np.all(np.isfinite(jac)) and np.all(np.isfinite(jt))
    # finite differences with the already-compiled cycle and initialisation
    h, ht = 1e-2, 1e-3

    def fc(dx):
        return np.asarray(cycle(targets, st0, nav(r + dx, v), 2.0)[1].thrust_accel_cmd_mps2)

    def ti(dv):
        return float(init_jit(tg, nav(rr, vv + dv, g=g, m=15_100.0), site, DOWN, ZERO).tgo0_s)

    e = np.eye(3)
    fd = np.stack([(fc(e[k] * h) - fc(-e[k] * h)) / (2 * h) for k in range(3)], -1)
    fdt = np.array([(ti(e[k] * ht) - ti(-e[k] * ht)) / (2 * ht) for k in range(3)])
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(jt, fdt, rtol=1e-4, atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.2, 5.0), st.floats(-3.0, 3.0), st.floats(-5.0, 5.0))
def test_thrust_direction_angles_put_body_x_on_thrust(ax, ay, az):
    a = jnp.array([ax, ay, az])
    ang = D.thrust_direction_angles(a)
    g = np.asarray(D.body_from_guidance(ang))
    np.testing.assert_allclose(g[0], np.asarray(a) / np.linalg.norm(a), atol=1e-12)
    # independent: the seed's tangents
    th, ps = float(ang[0]), float(ang[1])
    assert math.tan(th) == pytest.approx(-az / ax, rel=1e-9, abs=1e-12)
    assert math.tan(ps) == pytest.approx(ay / math.hypot(ax, az), rel=1e-9, abs=1e-12)
    assert float(ang[2]) == 0.0


def test_throttle_bands():
    p = D.default_throttle()
    rated = float(p.rated_thrust_n)
    # the engine's rating (10,500 lbf, the vehicle's) and FMAX [LGC] at the full-throttle position
    assert rated == pytest.approx(10_500.0 * 0.45359237 * 9.80665)
    ftp = 43_454.7 / rated
    assert float(p.ftp_fraction) == pytest.approx(ftp) and 0.92 < ftp < 0.94
    # hysteresis: leave the FTP below 60 % (the avoided band's lower edge), return to it only
    # above the FTP itself (93.0 %); in between, throttleable and clipped at 60 %
    cases = [  # (required fraction, at_ftp before) -> (throttle, at_ftp after)
        (0.05, 0.0, 0.10, 0.0), (0.35, 0.0, 0.35, 0.0), (0.59, 0.0, 0.59, 0.0),
        (0.61, 0.0, 0.60, 0.0), (0.92, 0.0, 0.60, 0.0), (0.94, 0.0, ftp, 1.0), (1.5, 0.0, ftp, 1.0),
        (0.61, 1.0, ftp, 1.0), (0.59, 1.0, 0.59, 0.0), (0.05, 1.0, 0.10, 0.0)]
    for f, ftp, thr, ftp_after in cases:
        t, thrust, a = D.throttle_command(f * rated, ftp, p)
        assert float(t) == pytest.approx(thr)
        assert float(thrust) == pytest.approx(thr * rated)
        assert float(a) == ftp_after


def test_default_targets_chain_high_gate_and_low_gate():
    t = D.default_descent_targets()
    ft = units.FT
    p1, p2 = t.phase1, t.phase2
    # phase-1 end = Apollo 11 high gate in the vertical channel
    assert float(p1.position_m[0]) == pytest.approx(7129 * ft, rel=1e-9)
    assert float(p1.velocity_mps[0]) == pytest.approx(-125 * ft, rel=1e-9)
    assert float(p2.position_m[0]) == pytest.approx(410 * ft)
    assert float(p2.velocity_mps[0]) == pytest.approx(-10 * ft)
    assert float(p2.velocity_mps[2]) == pytest.approx(60 * ft)
    # independent: integrate the linear net acceleration (a_T(0) + g → end accel) over T*_GO
    T = float(t.tgo2_s)
    g = np.array([-D.moon.MU_M3PS2 / D.moon.RADIUS_M ** 2, 0.0, 0.0])
    a0 = np.asarray(t.phase2_start_thrust_accel_mps2) + g
    a2 = np.asarray(p2.acceleration_mps2)
    acc = lambda s, rr, vv: a0 + (a2 - a0) * s / T  # noqa: E731
    r, v = rk4(np.asarray(p1.position_m), np.asarray(p1.velocity_mps), acc, 0.0, T, 400)
    np.testing.assert_allclose(r, np.asarray(p2.position_m), atol=1e-6)
    np.testing.assert_allclose(v, np.asarray(p2.velocity_mps), atol=1e-9)
    assert np.linalg.norm(np.asarray(t.phase2_start_thrust_accel_mps2)) == pytest.approx(2.6)
    # and the flown phase 2 from that start meets the same end (linear law, flat gravity)
    c0, c1, _ = analytic_linear(np.asarray(p1.position_m), np.asarray(p1.velocity_mps),
                                np.asarray(p2.position_m), np.asarray(p2.velocity_mps), T)
    np.testing.assert_allclose(c0 + c1 * T, a0, atol=1e-9)
    np.testing.assert_allclose(c0, a2, atol=1e-9)


# --- hover to touchdown ---------------------------------------------------------------------------

hover_jit = jax.jit(D.hover_to_touchdown_accel)


def test_hover_vertical_constant_deceleration_and_sink():
    t = D.default_descent_targets()
    hh, hs = float(t.hover_altitude_m), float(t.sink_rate_mps)
    h0, hd0 = 125.0, -3.05
    expected = (hd0 ** 2 - hs ** 2) / (2 * (h0 - hh))                 # kinematics
    t_arr = 2 * (h0 - hh) / (abs(hd0) + abs(hs))
    r, v = SITE + np.array([h0, 0.0, 0.0]), np.array([hd0, 0.0, 0.0])

    def acc(tt, rr, vv):
        a = hover_jit(t, D.PHASE_HOVER_APPROACH, jnp.asarray(rr), jnp.asarray(vv),
                      rr[0] - R0, vv[0], jnp.asarray(SITE), jnp.zeros(3))
        return np.asarray(a)

    # along the path the command stays at the constant value
    rr, vv = r, v
    for k in range(5):
        rr, vv = rk4(rr, vv, acc, 0, t_arr * 0.18, 60)
        assert float(acc(0, rr, vv)[0]) == pytest.approx(expected, rel=1e-5)
    # to 90 % of the arrival time (the last ≈ 2 m are the guard's, next test)
    t1 = t_arr * 0.9
    r1, v1 = rk4(r, v, acc, 0, t1, 600)
    assert r1[0] - R0 == pytest.approx(h0 + hd0 * t1 + 0.5 * expected * t1 ** 2, abs=1e-4)
    assert v1[0] == pytest.approx(hd0 + expected * t1, abs=1e-5)
    assert (r1[0] - R0 - hh) > abs(v1[0]) / float(t.sink_rate_gain_per_s)     # the guard not yet active
    # phase 4: constant sink rate loop from a perturbed rate: ḣ − ḣ_s decays as exp(−K t)
    k = float(t.sink_rate_gain_per_s)

    def acc4(tt, rr, vv):
        return np.asarray(hover_jit(t, D.PHASE_VERTICAL_DESCENT, jnp.asarray(rr), jnp.asarray(vv),
                                    rr[0] - R0, vv[0], jnp.asarray(SITE), jnp.zeros(3)))

    r4, v4 = rk4(SITE + np.array([20.0, 0, 0]), np.array([-2.0, 0.0, 0.0]), acc4, 0, 3.0, 300)
    assert v4[0] - hs == pytest.approx((-2.0 - hs) * math.exp(-k * 3.0), rel=1e-6)


def test_hover_deceleration_is_bounded_just_above_the_hover_altitude():
    """Within |ḣ|/K_s of h_HOV the constant deceleration is taken over that height: ḧ =
    K_s (ḣ² − ḣ_s²) / (2|ḣ|), so d(ḣ²)/dt = −K_s (ḣ² − ḣ_s²) and the squared rate error decays
    as exp(−K_s t) (closed form), instead of (ḣ² − ḣ_s²)/(2 Δh) → ∞ as Δh → 0 (dispersed runs
    went to full throttle 1 cm above h_HOV, climbed and turned over)."""
    t = D.default_descent_targets()
    hh, hs, k = float(t.hover_altitude_m), float(t.sink_rate_mps), float(t.sink_rate_gain_per_s)

    def acc(tt, rr, vv):
        return np.asarray(hover_jit(t, D.PHASE_HOVER_APPROACH, jnp.asarray(rr), jnp.asarray(vv),
                                    rr[0] - R0, vv[0], jnp.asarray(SITE), jnp.zeros(3)))

    # 1 cm above h_HOV, 0.1 m/s faster than the sink rate: the old law asked ≈ 10 m/s² of lift
    hd = hs - 0.1
    r, v = SITE + np.array([hh + 0.01, 0.0, 0.0]), np.array([hd, 0.0, 0.0])
    assert (hd ** 2 - hs ** 2) / (2 * 0.01) > 9.0
    a = float(acc(0, r, v)[0])
    assert a == pytest.approx(k * (hd ** 2 - hs ** 2) / (2 * abs(hd)), rel=1e-12)
    assert 0.0 < a <= k * abs(hd - hs)
    # the squared rate error decays at K_s while the guard holds (h stays above h_HOV here)
    r0, v0 = SITE + np.array([hh + 1.5, 0.0, 0.0]), np.array([hs - 0.5, 0.0, 0.0])
    r1, v1 = rk4(r0, v0, acc, 0, 1.0, 400)
    assert r1[0] - R0 > hh
    assert v1[0] ** 2 - hs ** 2 == pytest.approx((v0[0] ** 2 - hs ** 2) * math.exp(-k * 1.0), rel=1e-7)


def test_hover_thrust_stays_upward_at_least_minimum_throttle():
    """A net command more downward than gravity (a fast climb: the sink-rate loop asks ḧ < −g)
    keeps the thrust upward at the minimum-throttle acceleration, its lateral part unchanged;
    a command above that floor passes as a_net − g."""
    t = D.default_descent_targets()
    m, g = 7000.0, np.array([-1.62, 0.0, 0.0])
    a_min = float(t.throttle.min_fraction) * float(t.throttle.rated_thrust_n) / m
    f = jax.jit(D.hover_thrust_acceleration)
    a = np.asarray(f(t, jnp.array([-4.0, 0.3, -0.2]), jnp.asarray(g), jnp.asarray(SITE), m))
    np.testing.assert_allclose(a, [a_min, 0.3, -0.2], rtol=1e-12)
    a = np.asarray(f(t, jnp.array([0.1, 0.3, -0.2]), jnp.asarray(g), jnp.asarray(SITE), m))
    np.testing.assert_allclose(a, [1.72, 0.3, -0.2], rtol=1e-12)


def test_hover_horizontal_constant_deceleration_to_hover_point_then_null():
    t = D.default_descent_targets()
    d0, s0 = 436.0, 18.3
    a_exp = s0 ** 2 / (2 * d0)
    t_arr = 2 * d0 / s0
    r = SITE + np.array([300.0, 0.0, -d0])
    v = np.array([0.0, 0.0, s0])

    def acc(tt, rr, vv):
        a = np.array(hover_jit(t, D.PHASE_HOVER_APPROACH, jnp.asarray(rr), jnp.asarray(vv),
                                300.0, -100.0, jnp.asarray(SITE), jnp.zeros(3)))
        a[0] = 0.0  # horizontal channel only
        return a

    assert float(acc(0, r, v)[2]) == pytest.approx(-a_exp, rel=1e-12)
    r1, v1 = rk4(r, v, acc, 0, 0.5 * t_arr, 200)
    assert float(acc(0, r1, v1)[2]) == pytest.approx(-a_exp, rel=1e-5)
    assert r1[2] == pytest.approx(-d0 + s0 * 0.5 * t_arr - 0.5 * a_exp * (0.5 * t_arr) ** 2, abs=1e-3)
    t2 = 0.98 * t_arr                                     # still outside the 0.1 m capture
    r2, v2 = rk4(r, v, acc, 0, t2, 400)
    assert r2[2] == pytest.approx(-d0 * (1 - t2 / t_arr) ** 2, abs=1e-4)
    assert v2[2] == pytest.approx(s0 * (1 - t2 / t_arr), abs=1e-5)
    # cross-track velocity is nulled at the gain's rate in the vertical descent
    kv = float(t.lateral_velocity_gain_per_s)
    a4 = np.asarray(hover_jit(t, D.PHASE_VERTICAL_DESCENT, jnp.asarray(SITE + np.array([20.0, 0, 0])),
                              jnp.array([0.0, 0.4, -0.3]), 20.0, 0.0, jnp.asarray(SITE), jnp.zeros(3)))
    np.testing.assert_allclose(a4[1:], -kv * np.array([0.4, -0.3]), atol=1e-12)


def test_phase_switches_and_touchdown():
    t = D.default_descent_targets()
    r = SITE + np.array([3000.0, 200.0, -20000.0])
    v = np.array([-20.0, 5.0, 300.0])
    s = init_jit(t, nav(r, v), SITE, DOWN, ZERO, tgo0_s=3.0)
    s, o = cycle(t, s, nav(r, v), 2.0)
    assert float(o.phase) == 1.0 and float(o.tgo_s) == pytest.approx(1.0)
    s, o = cycle(t, s, nav(r, v), 2.0)
    assert float(o.phase) == 2.0 and float(o.tgo_s) == pytest.approx(float(t.tgo2_s))
    s = replace(s, tgo0_s=jnp.asarray(1.0), t_phase_s=jnp.asarray(0.0))
    s, o = cycle(t, s, nav(SITE + np.array([120.0, 0, -400.0]), np.array([-3.0, 0, 18.0])), 2.0)
    assert float(o.phase) == 3.0
    s, o = cycle(t, s, nav(SITE + np.array([30.0, 0, 0]), np.array([-0.9, 0, 0])), 2.0)
    assert float(o.phase) == 4.0 and float(o.engine_off) == 0.0
    s, o = cycle(t, s, nav(SITE + np.array([1.0, 0, 0]), np.array([-0.9, 0, 0])), 2.0)
    assert float(o.phase) == 5.0 and float(o.engine_off) == 1.0 and float(o.throttle) == 0.0


def test_coefficients_and_attitude_held_below_tgo_min():
    t = flat_targets()
    r = SITE + np.array([3000.0, 200.0, -20000.0])
    v = np.array([-20.0, 5.0, 300.0])
    s = init_jit(t, nav(r, v), SITE, DOWN, ZERO, tgo0_s=13.0)
    s1, o1 = cycle(t, s, nav(r, v), 2.0)                   # T_GO 11 ≥ 10: recomputed
    assert float(o1.attitude_hold) == 0.0
    r2 = r + np.array([5.0, -3.0, 7.0])
    s2, o2 = cycle(t, s1, nav(r2, v), 2.0)                 # T_GO 9 < 10: held
    assert float(o2.attitude_hold) == 1.0
    np.testing.assert_array_equal(np.asarray(s2.coeffs.c_const), np.asarray(s1.coeffs.c_const))
    np.testing.assert_array_equal(np.asarray(o2.attitude_cmd_rad), np.asarray(o1.attitude_cmd_rad))
    expected = -G_FLAT + np.asarray(s1.coeffs.c_const) + np.asarray(s1.coeffs.c_tgo) * 9.0
    np.testing.assert_allclose(np.asarray(o2.thrust_accel_cmd_mps2), expected, atol=1e-12)


# --- landing-site redesignation -------------------------------------------------------------------
# Plane geometry: a site on a very large sphere (radius 1e10 m) is the flat-surface limit, where
# "up" is +X everywhere to ~1e-7 rad.
RB = 1.0e10
SITE_B = np.array([RB, 0.0, 0.0])


def nav_b(r, v):
    return D.NavInput(position_m=jnp.asarray(r), velocity_mps=jnp.asarray(v),
                      gravity_mps2=jnp.asarray(G_FLAT), altitude_m=jnp.asarray(r[0] - RB),
                      altitude_rate_mps=jnp.asarray(v[0]), mass_kg=jnp.asarray(10_000.0))


def test_window_angle_site_matches_plane_trigonometry():
    t = replace(D.default_descent_targets(), redesignation_project_to_sphere=jnp.asarray(0.0))
    H, theta, alpha = 1500.0, math.radians(35.0), math.radians(60.0)
    r = SITE_B + np.array([H, 0.0, -8000.0])
    body = rot_y(theta)                                     # pitched back θ, no yaw, no roll
    res = D.designate_site(t, jnp.asarray(r), body, alpha, jnp.asarray(SITE_B))
    # depression of the sight line below the horizon is α − θ: the site is H / tan(α − θ) ahead
    dz = H / math.tan(alpha - theta)
    np.testing.assert_allclose(np.asarray(res.site_g), SITE_B + np.array([0.0, 0.0, -8000.0 + dz]), atol=2e-3)
    assert float(res.los_distance_m) == pytest.approx(H / math.sin(alpha - theta))
    assert float(res.azimuth_change_rad) == pytest.approx(0.0, abs=1e-12)
    # the crew turns the LEM by φ about its thrust axis: independent Rodrigues in numpy
    phi = math.radians(20.0)
    body2 = rot_x(phi) @ rot_y(theta)
    res2 = D.designate_site(t, jnp.asarray(r), body2, alpha, jnp.asarray(SITE_B))
    xb = np.array([math.cos(theta), 0.0, -math.sin(theta)])
    los0 = np.array([math.sin(theta - alpha), 0.0, math.cos(theta - alpha)])
    los = (los0 * math.cos(phi) + np.cross(xb, los0) * math.sin(phi)
           + xb * (xb @ los0) * (1 - math.cos(phi)))
    p = r + (RB - r[0]) / los[0] * los
    np.testing.assert_allclose(np.asarray(res2.site_g), p, atol=2e-3)
    np.testing.assert_allclose(np.asarray(res2.los_g), los, atol=1e-12)
    # φ: signed turn about up (+X) from the old sight direction (+Z) to the new one
    assert float(res2.azimuth_change_rad) == pytest.approx(math.atan2(-(p[1] - r[1]), p[2] - r[2]), abs=1e-12)
    # the hover point is h_HOV above the new site
    np.testing.assert_allclose(np.asarray(res2.hover_point_g), p + np.array([float(t.hover_altitude_m), 0, 0]),
                               atol=2e-3)
    # sphere projection keeps the site on the sphere through the old site
    res3 = D.designate_site(D.default_descent_targets(), jnp.asarray(r), body2, alpha, jnp.asarray(SITE_B))
    assert float(jnp.linalg.norm(res3.site_g)) == pytest.approx(RB, rel=1e-15)
    assert np.linalg.norm(np.asarray(res3.site_g) - p) < 2.0


def test_new_phase2_trajectory_parameters_match_plane_geometry():
    """M-PD11 (α_in, λ_in, a_T(0)) against plane trigonometry: pitched back θ with no roll the
    sight line at window angle α is depressed α − θ below the horizon (α_in), the thrust axis
    makes π/2 − α with the reversed sight line (λ_in), and the redefined a_T(0) lies along the
    present thrust axis; rolled by φ, a_T(0) stays λ_in from −χ in the vertical plane of χ."""
    t = replace(D.default_descent_targets(), redesignation_project_to_sphere=jnp.asarray(0.0))
    H, theta, alpha = 1500.0, math.radians(35.0), math.radians(60.0)
    r = SITE_B + np.array([H, 0.0, -8000.0])
    a0 = float(np.linalg.norm(np.asarray(t.phase2_start_thrust_accel_mps2)))
    res = D.designate_site(t, jnp.asarray(r), rot_y(theta), alpha, jnp.asarray(SITE_B))
    assert float(res.flight_path_angle_rad) == pytest.approx(alpha - theta, abs=2e-6)   # up tilts 8e-7 rad
    assert float(res.thrust_angle_rad) == pytest.approx(math.pi / 2 - alpha, abs=1e-12)
    xb = np.array([math.cos(theta), 0.0, -math.sin(theta)])
    np.testing.assert_allclose(np.asarray(res.start_thrust_accel_g), a0 * xb, atol=1e-6)
    phi = math.radians(20.0)
    res2 = D.designate_site(t, jnp.asarray(r), rot_x(phi) @ rot_y(theta), alpha, jnp.asarray(SITE_B))
    chi = np.asarray(res2.los_g)
    up = r / np.linalg.norm(r)                                      # the local vertical at the LEM
    assert float(res2.flight_path_angle_rad) == pytest.approx(math.asin(-chi @ up), abs=1e-9)
    a = np.asarray(res2.start_thrust_accel_g)
    assert np.linalg.norm(a) == pytest.approx(a0, rel=1e-12)
    assert math.acos(np.clip(-chi @ a / a0, -1, 1)) == pytest.approx(float(res2.thrust_angle_rad), abs=1e-9)
    assert abs(np.dot(np.cross(chi, up), a)) < 1e-9 * a0            # in the vertical plane of χ
    assert a @ up > 0.0


def test_redesignate_moves_phase2_targets_and_coefficients():
    t = replace(D.default_descent_targets(), redesignation_project_to_sphere=jnp.asarray(0.0))
    r = SITE_B + np.array([1500.0, 0.0, -8000.0])
    v = np.array([-30.0, 0.0, 120.0])
    s = D.initialize_guidance(t, nav_b(r, v), SITE_B, DOWN, ZERO, tgo0_s=1.0)
    s, o = cycle(t, s, nav_b(r, v), 2.0)
    assert float(o.phase) == 2.0
    body = rot_x(math.radians(15.0)) @ rot_y(math.radians(35.0))
    s2, res = D.redesignate(t, s, nav_b(r, v), body, math.radians(60.0))
    assert float(res.valid) == 1.0
    new_site = np.asarray(res.site_g)
    phi = float(res.azimuth_change_rad)
    # independent: the phase-2 end offset and velocity turn by φ about up in the (Y, Z) plane
    off = np.asarray(t.phase2.position_m)
    vel = np.asarray(t.phase2.velocity_mps)

    def turn(x):   # the seed's v'_Y = v_Y cos φ − v_Z sin φ, v'_Z = v_Y sin φ + v_Z cos φ
        y, z = x[1], x[2]
        return np.array([x[0], y * math.cos(phi) - z * math.sin(phi), y * math.sin(phi) + z * math.cos(phi)])

    rd = new_site + turn(off)
    vd = turn(vel)
    got_r, got_v = D.phase_target_g(t.phase2, s2, s2.t_s + s2.tgo_s)
    np.testing.assert_allclose(np.asarray(got_r), rd, atol=2e-3)
    np.testing.assert_allclose(np.asarray(got_v), vd, atol=1e-4)
    c0, c1, _ = analytic_linear(r, v, rd, vd, float(s2.tgo_s))
    np.testing.assert_allclose(np.asarray(s2.coeffs.c_const), c0, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(np.asarray(s2.coeffs.c_tgo), c1, rtol=1e-9, atol=1e-7)
    # not in phase 2 / switched off: nothing changes
    s_off, res_off = D.redesignate(replace(t, redesignation_enabled=jnp.asarray(0.0)), s, nav_b(r, v),
                                   body, math.radians(60.0))
    assert float(res_off.valid) == 0.0
    np.testing.assert_array_equal(np.asarray(s_off.site_epoch_g), np.asarray(s.site_epoch_g))


def test_rotation_helper_matches_rodrigues():
    rng = np.random.default_rng(3)
    for _ in range(5):
        v, w = rng.normal(size=3), rng.normal(size=3)
        th = np.linalg.norm(w)
        k = w / th
        ref = v * math.cos(th) + np.cross(k, v) * math.sin(th) + k * (k @ v) * (1 - math.cos(th))
        np.testing.assert_allclose(np.asarray(D.rotate_by_rotation_vector(jnp.asarray(v), jnp.asarray(w))),
                                   ref, atol=1e-12)
    np.testing.assert_allclose(np.asarray(D.rotate_by_rotation_vector(jnp.ones(3), jnp.zeros(3))), np.ones(3))


@pytest.mark.parametrize("a_avail", [3.0, 4.5, 1.2])
def test_fill_braking_keeps_vertical_and_crossrange_and_uses_the_thrust(a_avail):
    """M-PD8 at the full-throttle position: the thrust magnitude is the available one, the up and
    cross components (site axes) are the commanded ones, the braking component keeps its sign;
    when up and cross alone exceed the thrust the command is returned unchanged."""
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    g_from_site = q * np.sign(np.linalg.det(q))           # a proper rotation, columns up/cross/down
    a_site = np.array([1.0, 0.4, -2.0])
    a_t = g_from_site @ a_site
    out = np.asarray(D.fill_braking(jnp.asarray(a_t), a_avail, jnp.asarray(g_from_site)))
    o_site = g_from_site.T @ out
    if a_avail ** 2 > a_site[0] ** 2 + a_site[1] ** 2:
        assert np.linalg.norm(out) == pytest.approx(a_avail, rel=1e-12)
        np.testing.assert_allclose(o_site[:2], a_site[:2], atol=1e-12)
        assert o_site[2] < 0.0
        assert o_site[2] == pytest.approx(-math.sqrt(a_avail ** 2 - a_site[0] ** 2 - a_site[1] ** 2), rel=1e-12)
    else:
        np.testing.assert_allclose(out, a_t, atol=1e-15)


def test_hover_translation_holds_altitude_then_descends():
    """M-PD9a (h_des = h_now): in the vertical descent with the site 200 m away the LEM is flown
    there at constant altitude; integrated (RK4 here) it arrives within the translate radius with
    the altitude held to the sink loop's lag (|Δh| ≈ |ḣ₀|/K_s, 5 % allowed), and then the constant-sink law
    takes over (ḧ = −K_s (ḣ − ḣ_s) with the lateral velocity nulled)."""
    t = D.default_descent_targets()
    ks, hs = float(t.sink_rate_gain_per_s), float(t.sink_rate_mps)
    h0, hd0 = 30.0, -0.5
    r = SITE + np.array([h0, 0.0, -200.0])
    v = np.array([hd0, 0.0, 0.0])

    def acc(tt, rr, vv):
        return np.asarray(hover_jit(t, D.PHASE_VERTICAL_DESCENT, jnp.asarray(rr), jnp.asarray(vv),
                                    rr[0] - R0, vv[0], jnp.asarray(SITE), jnp.zeros(3)))

    a0 = acc(0, r, v)
    assert a0[0] == pytest.approx(-ks * hd0, rel=1e-12)               # hold: ḣ → 0, not the sink rate
    assert a0[2] > 0.0                                                 # toward the site
    rr, vv, elapsed = r, v, 0.0
    while abs(rr[2]) > float(t.hover_translate_m) and elapsed < 200.0:
        rr, vv = rk4(rr, vv, acc, 0, 1.0, 10)
        elapsed += 1.0
        assert abs((rr[0] - R0) - h0) <= 1.05 * abs(hd0) / ks           # altitude held all the way
    assert elapsed >= (200.0 - float(t.hover_translate_m)) / float(t.hover_translate_speed_mps)
    assert elapsed < 200.0
    near = acc(0, rr, vv)
    assert near[0] == pytest.approx(-ks * (vv[0] - hs), rel=1e-9)      # descent resumed


def test_hover_velocity_update_every_cycle_with_full_weight():
    """M-PD9b: from the hover phases the LR velocity replaces the LGC's every cycle (W_v = 1);
    before them, the seed's 8-s period and W_v = 1 − h/C_v."""
    p = MX.default_mixing_params()
    st = MX.MixingState(since_altitude_mix_s=jnp.asarray(2.0), since_velocity_mix_s=jnp.asarray(2.0))
    v_imu, v_lr = jnp.array([1.0, 2.0, 3.0]), jnp.array([1.5, 1.0, 3.2])
    h = 20.0
    _, out_hover = MX.mixing_step(p, st, 2.0, h, v_imu, h, v_lr, 1.0, 1.0, D.PHASE_VERTICAL_DESCENT, 0.0)
    np.testing.assert_allclose(np.asarray(out_hover.velocity_correction_mps), np.asarray(v_lr - v_imu), atol=1e-15)
    _, out_p2 = MX.mixing_step(p, st, 2.0, h, v_imu, h, v_lr, 1.0, 1.0, D.PHASE_VISIBILITY, 60.0)
    assert float(out_p2.velocity_applied) == 0.0                       # 4 s since the last mix < 8 s
    _, off = MX.mixing_step(dataclasses.replace(p, hover_velocity_update=jnp.asarray(0.0)), st, 2.0, h, v_imu, h,
                            v_lr, 1.0, 1.0, D.PHASE_VERTICAL_DESCENT, 0.0)
    assert float(off.velocity_applied) == 0.0


@pytest.mark.parametrize("recent", [None, (0.67, 0.65, 0.63, 0.61), (0.66, 0.655, 0.65, 0.61)])
def test_the_throttle_recoverys_time_derivative_moves_the_braking_thrust_not_the_vertical(recent):
    """M-PD8 with the switch time's derivative on the thrust vector (``ftp_thrust_vector``): at the
    full-throttle position the up and cross components are the commanded ones and braking takes
    the excess (``fill_braking``), so when the recovery's time moves (the required thrust crossing
    60 % between two cycles, δt* = Δt δm / (m_prev − m_now)), the mean thrust over the cycle gains
    (T_new − T_old) δm / (m_now − m_prev) with T_new − T_old = m (a_T − a_fill): along downrange
    only. Checked against that closed form (a_fill by hand: the thrust's magnitude at the FTP with
    a_T's up and cross components), on top of the pathwise δF along â_T. With the last four
    cycles' demand (``recent``) the slope is their secant over the window (4 cycles, the seed's
    8-s altitude mixing): for a demand linear in time the same as the last step's."""
    p = dataclasses.replace(D.default_throttle(), crossing_window_cycles=jnp.asarray(4.0))  # the LGC sets 4: 8-s mixing
    rated, f_ftp = float(p.rated_thrust_n), float(p.ftp_fraction * p.rated_thrust_n)
    m, up, cross = 10_000.0, 1.0, 0.2
    f_req = 0.59 * rated                                   # just below the exit, from 0.61 a cycle ago
    down = -math.sqrt((f_req / m) ** 2 - up ** 2 - cross ** 2)
    a_t = np.array([up, cross, down])
    site = jnp.eye(3)                                      # site axes (up, cross, downrange) = G

    def vector(f):
        past = 0.61 * rated if recent is None else jnp.asarray(recent) * rated
        thr, thrust, at_ftp, a_dir = D.ftp_thrust_vector(jnp.asarray(a_t), f, 1.0, p, past, m, site,
                                                         jnp.asarray(True))
        return thrust * a_dir / jnp.linalg.norm(a_dir), (thr, at_ftp)

    (t_vec, (thr, at_ftp)), (d_vec, _) = jax.jvp(vector, (jnp.asarray(f_req),), (jnp.asarray(1.0),))
    assert float(at_ftp) == 0.0 and float(thr) == pytest.approx(0.59)          # the recovery, this cycle
    np.testing.assert_allclose(np.asarray(t_vec), m * a_t, rtol=1e-12)
    a_fill = np.array([up, cross, -math.sqrt((f_ftp / m) ** 2 - up ** 2 - cross ** 2)])
    oldest = 0.61 if recent is None else recent[0]
    cycles = 1.0 if recent is None else 4.0
    salt = (1.0 / rated) / ((0.59 - oldest) / cycles)      # δm / (m_now − m_prev) per cycle, per newton of δF
    expected = a_t / np.linalg.norm(a_t) + m * (a_t - a_fill) * salt
    np.testing.assert_allclose(np.asarray(d_vec), expected, rtol=1e-9, atol=1e-12)
    assert float(d_vec[0]) == pytest.approx(up / np.linalg.norm(a_t), rel=1e-9)  # the vertical: pathwise only


def test_the_ftp_switchs_window_is_the_mixing_period_in_cycles():
    """``crossing_window_cycles`` 0 (default) takes the radar updates' period: the seed's 8-s
    mixing over the 2-s cycle, 4; the flown schedule's every-cycle updates, 1; a value set wins."""
    from lemsim.lgc.computer import LgcParams, crossing_window_cycles

    p = LgcParams.default()
    assert float(p.targets.throttle.crossing_window_cycles) == 0.0
    assert float(crossing_window_cycles(p, 2.0)) == 8.0 / 2.0
    flown = dataclasses.replace(p, mixing=dataclasses.replace(p.mixing, schedule=jnp.asarray(1.0)))
    assert float(crossing_window_cycles(flown, 2.0)) == 1.0
    set2 = dataclasses.replace(p, targets=dataclasses.replace(
        p.targets, throttle=dataclasses.replace(p.targets.throttle, crossing_window_cycles=jnp.asarray(2.0))))
    assert float(crossing_window_cycles(set2, 2.0)) == 2.0
