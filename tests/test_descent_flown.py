"""Tests of the flown (Luminary 099) descent law, src/lemsim/lgc/descent_flown.py.

Every check is against something written here, not by the module: numpy.roots of the
time-to-go cubic, the target polynomial trajectory r(τ) = R_T + V_T τ + A_T τ²/2 + J τ³/6, a
numpy linear solve of the quadratic-profile conditions, Luminary's published A_CG and its
lead-time coefficient form, a numpy RK4 double integrator flown by the law, the throttle
thresholds converted here from pulses, the Data Book's foot-unit remarks, spherical geometry of
the ignition point. The closed loop (the `descent-flown` scenario) is checked against the issue's
touchdown bounds and Apollo 11's event times; the figures it misses are marked xfail (strict),
with the measured value in the reason.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lemsim  # noqa: F401  (float64)
from lemsim.lgc import descent as D
from lemsim.lgc import descent_flown as F
from lemsim.pytree import replace

FT = 0.3048
PAD = F.apollo11_pad_load()
BR, AP = PAD.braking, PAD.approach


def np_(x):
    return np.asarray(x, dtype=float)


def quad_profile_np(r, v, rt, vt, at, t):
    """(B, C) of a(τ) = A_T + B τ + C τ² reaching (R_T, V_T) at τ = 0 from (r, v) at τ = −t:
    the two conditions integrated from τ = −t to 0, solved per axis with numpy."""
    T = -t
    # v(T) = V_T + A_T T + B T²/2 + C T³/3 ;  r(T) = R_T + V_T T + A_T T²/2 + B T³/6 + C T⁴/12
    m = np.array([[T ** 2 / 2, T ** 3 / 3], [T ** 3 / 6, T ** 4 / 12]])
    out_b, out_c = np.zeros(3), np.zeros(3)
    for i in range(3):
        rhs = np.array([v[i] - vt[i] - at[i] * T, r[i] - rt[i] - vt[i] * T - at[i] * T ** 2 / 2])
        out_b[i], out_c[i] = np.linalg.solve(m, rhs)
    return out_b, out_c


def cubic_np(r_z, v_z, tgt):
    """The time-to-go cubic in the positive time to go (highest power first, numpy.roots order)."""
    j, a, vt, rt = float(tgt.jerk_down_mps3), float(tgt.acceleration_mps2[2]), float(tgt.velocity_mps[2]), \
        float(tgt.position_m[2])
    return [-j, 6 * a, -(18 * vt + 6 * v_z), 24 * (rt - r_z)]


def on_target(tgt, tau, jerk):
    """State on the target polynomial trajectory at τ (negative before the target)."""
    rt, vt, at = np_(tgt.position_m), np_(tgt.velocity_mps), np_(tgt.acceleration_mps2)
    r = rt + vt * tau + at * tau ** 2 / 2 + jerk * tau ** 3 / 6
    v = vt + at * tau + jerk * tau ** 2 / 2
    a = at + jerk * tau
    return r, v, a


solve = jax.jit(F.solve_ttf, static_argnums=2)
command = jax.jit(F.acceleration_command)


# --- FL-3: time to go ---------------------------------------------------------------------------------

@pytest.mark.parametrize("r_z,v_z,tgt", [
    (-436_655.657, 1690.26, BR),        # Apollo 11 throttle-up point (RIGNZ, VIGN)
    (-300_000.0, 1400.0, BR),
    (-60_000.0, 600.0, BR),
    (-8_000.0, 150.0, AP),
    (-2_500.0, 60.0, AP),
])
def test_ttf_is_the_smallest_positive_root_of_the_cubic(r_z, v_z, tgt):
    roots = np.roots(cubic_np(r_z, v_z, tgt))
    real = np.sort(roots[(abs(roots.imag) < 1e-6) & (roots.real > 0)].real)
    t, conv = solve(F.ttf_cubic(r_z, v_z, tgt), jnp.asarray(1.1 * real[0] + 5.0), 40)
    assert float(conv) == 1.0
    np.testing.assert_allclose(float(t), real[0], rtol=1e-10)
    # and the root is where the quadratic profile's downrange jerk is the target jerk
    r = np.array([0.0, 0.0, r_z]); v = np.array([0.0, 0.0, v_z])
    b, _ = quad_profile_np(r, v, np_(tgt.position_m), np_(tgt.velocity_mps), np_(tgt.acceleration_mps2), real[0])
    np.testing.assert_allclose(b[2], float(tgt.jerk_down_mps3), rtol=1e-6, atol=1e-12)


def test_ttf_from_the_pad_guess_at_ignition():
    """From the pad guess (600 s) at the Apollo 11 throttle-up state Newton finds the braking root."""
    roots = np.roots(cubic_np(F.A11_RIGNZ_M, F.A11_VIGN_M_PER_CS * 100, BR))
    real = np.sort(roots[(abs(roots.imag) < 1e-6) & (roots.real > 0)].real)
    t, conv = solve(F.ttf_cubic(F.A11_RIGNZ_M, F.A11_VIGN_M_PER_CS * 100, BR), PAD.ttf_guess_s, 40)
    np.testing.assert_allclose(float(t), real[0], rtol=1e-10)
    assert 500.0 < real[0] < 600.0


# --- FL-2: the law on the target trajectory, closed forms ------------------------------------------

@pytest.mark.parametrize("tgt", [BR, AP], ids=["braking", "approach"])
@pytest.mark.parametrize("tau", [-400.0, -150.0, -63.0, -13.0])
def test_command_on_the_target_polynomial_is_the_reference_acceleration(tgt, tau):
    jerk = np.array([4e-4, -3e-5, float(tgt.jerk_down_mps3)])      # any up/cross jerk
    r, v, a_ref = on_target(tgt, tau, jerk)
    t, _ = solve(F.ttf_cubic(r[2], v[2], tgt), jnp.asarray(-tau + 7.0), 40)
    np.testing.assert_allclose(float(t), -tau, rtol=1e-9)          # TTF = the true time to go
    a0 = command(jnp.asarray(r), jnp.asarray(v), tgt, t, 0.0)
    np.testing.assert_allclose(np_(a0), a_ref, atol=1e-9)
    lead = 2.2
    a_l = command(jnp.asarray(r), jnp.asarray(v), tgt, t, lead)
    np.testing.assert_allclose(np_(a_l), on_target(tgt, tau + lead, jerk)[2], atol=1e-9)


def test_command_equals_luminarys_published_and_lead_forms():
    rng = np.random.default_rng(7)
    for _ in range(20):
        t = rng.uniform(15.0, 600.0)
        r = rng.normal(0, 1, 3) * [3000, 500, 80000]
        v = rng.normal(0, 1, 3) * [50, 10, 800]
        rt, vt, at = np_(BR.position_m), np_(BR.velocity_mps), np_(BR.acceleration_mps2)
        published = at - 6 * (vt + v) / t + 12 * (rt - r) / t ** 2
        np.testing.assert_allclose(np_(command(r, v, BR, t, 0.0)), published, rtol=1e-10, atol=1e-10)
        # QUADGUID with LEADTIME: rho = lag-diminished over full time to go
        lead = 2.2
        rho = (t - lead) / t
        c_v, c_r, c_vd, c_a = 2 * rho ** 2 - rho, 3 * rho ** 2 - 2 * rho, 4 * rho ** 2 - 3 * rho, 6 * rho ** 2 - 6 * rho + 1
        lum = c_a * at - 6 * (c_vd * vt + c_v * v) / t + 12 * c_r * (rt - r) / t ** 2
        np.testing.assert_allclose(np_(command(r, v, BR, t, lead)), lum, rtol=1e-10, atol=1e-10)
        # the profile itself against the numpy solve of its two conditions
        b, c = quad_profile_np(r, v, rt, vt, at, t)
        bb, cc = F.profile_coefficients(jnp.asarray(r), jnp.asarray(v), BR, t)
        np.testing.assert_allclose(np_(bb), b, rtol=1e-8, atol=1e-14)
        np.testing.assert_allclose(np_(cc), c, rtol=1e-8, atol=1e-16)


def test_frame_with_unit_gain_zeroes_the_crossrange_jerk():
    """FL-1: with k = 1 the downrange axis is put so that the crossrange jerk of the profile is 0."""
    rng = np.random.default_rng(3)
    site = np.array([1_738_000.0, 0.0, 0.0])
    for _ in range(10):
        r = site + rng.normal(0, 1, 3) * [3000, 20000, 100000] + [12000, 0, -200000]
        v_rel = rng.normal(0, 1, 3) * [20, 40, 200] + [-20, 0, 1200]
        t = rng.uniform(60, 600)
        fr = np_(F.guidance_frame(jnp.asarray(site), jnp.asarray(r), jnp.asarray(v_rel), t, 1.0))
        np.testing.assert_allclose(fr.T @ fr, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(fr[:, 0], site / np.linalg.norm(site), atol=1e-12)
        rg, vg = fr.T @ (r - site), fr.T @ v_rel
        b, _ = quad_profile_np(rg, vg, np_(BR.position_m), np_(BR.velocity_mps), np_(BR.acceleration_mps2), t)
        assert abs(b[1]) < 1e-12 * (1 + abs(b[2]) + abs(b[0])), b
        # gain 0: the cross axis is perpendicular to the line of sight to the site instead
        f0 = np_(F.guidance_frame(jnp.asarray(site), jnp.asarray(r), jnp.asarray(v_rel), t, 0.0))
        assert abs(np.dot(f0[:, 1], site - r)) < 1e-6


# --- a double integrator flown by the law ----------------------------------------------------------

@pytest.mark.parametrize("tgt,tau0,dr,dv", [
    (BR, -300.0, [400.0, 300.0, -2000.0], [5.0, -3.0, 20.0]),
    (AP, -120.0, [60.0, -40.0, 150.0], [-2.0, 1.5, 4.0]),
])
def test_law_flies_a_double_integrator_to_the_target(tgt, tau0, dr, dv):
    """r'' = A_CG (uniform gravity cancelled by the thrust), RK4 in numpy with the command held
    over each 0.1 s step, TTF re-solved each step from the last one: the target is reached."""
    jerk = np.array([0.0, 0.0, float(tgt.jerk_down_mps3)])
    r, v, _ = on_target(tgt, tau0, jerk)
    r, v = r + dr, v + np.array(dv)
    h, t_guess = 0.1, -tau0
    cmd = jax.jit(lambda r, v, g: (lambda t: (command(r, v, tgt, t[0], 0.0), t[0]))(
        solve(F.ttf_cubic(r[2], v[2], tgt), g, 8)))
    t = t_guess
    while True:
        a, t = cmd(jnp.asarray(r), jnp.asarray(v), jnp.asarray(t_guess))
        a, t = np_(a), float(t)
        if t < 1.0:
            break
        # RK4 of r' = v, v' = a (a held): exact for a constant acceleration
        r, v = r + v * h + a * h ** 2 / 2, v + a * h
        t_guess = t - h
    rt, vt, at = np_(tgt.position_m), np_(tgt.velocity_mps), np_(tgt.acceleration_mps2)
    # t < 1 s left: the last second at the target acceleration ends at the target state
    assert np.linalg.norm(r + v * t + at * t ** 2 / 2 - rt) < 0.05, (r, v, t)
    assert np.linalg.norm(v + at * t - vt) < 0.02, (v, t)
    # and the initial errors were large (the law did the work)
    assert np.linalg.norm(dr) > 100.0


# --- FL-4: throttle ----------------------------------------------------------------------------------

def test_throttle_hysteresis_gives_one_recovery():
    n_per_pulse = 5.13309020e4 / 4096            # FEXTRA: 4096 pulses = 51,330.9020 N
    low, high = 2124.4 * n_per_pulse, 2348.0 * n_per_pulse
    p = D.default_throttle()
    demand = np.linspace(45_000.0, 3_000.0, 421)  # monotonically decreasing
    at, fracs, states = 1.0, [], []
    tc = jax.jit(lambda f, a: F.throttle_command(f, a, PAD, p))
    for f in demand:
        fr, _, at = tc(f, at)
        fracs.append(float(fr)); states.append(float(at))
    states = np.array(states)
    assert np.count_nonzero(np.diff(states) != 0) == 1             # one transition
    i = int(np.argmax(states < 0.5))
    assert demand[i] <= low < demand[i - 1]                        # at LOWCRIT, not at HIGHCRIT
    assert fracs[i - 1] == pytest.approx(float(p.ftp_fraction))
    np.testing.assert_allclose(fracs[i], demand[i] / float(p.rated_thrust_n))
    assert min(fracs) == pytest.approx(float(p.min_fraction))      # 3 kN clipped to 10 %
    # rising from below: full throttle only above HIGHCRIT
    at, first = 0.0, None
    for f in demand[::-1]:
        _, _, at = tc(f, at)
        if float(at) > 0.5 and first is None:
            first = f
    assert first > high and first - high < demand[0] - demand[1] + 1e-9


def test_braking_limit_keeps_vertical_and_crossrange():
    a = jnp.array([2.0, 0.5, -6.0])
    lim = np_(F.limit_braking(a, 4.0))
    np.testing.assert_allclose(lim[:2], [2.0, 0.5])
    np.testing.assert_allclose(np.linalg.norm(lim), 4.0)
    np.testing.assert_allclose(np_(F.limit_braking(a, 10.0)), np_(a))


# --- pad load -----------------------------------------------------------------------------------------

def test_pad_load_matches_the_data_books_foot_remarks():
    """The SI words against the table's ft / ft/s / ft/s² remarks, transcribed independently."""
    np.testing.assert_allclose(np_(BR.position_m), [171.835 * FT, 0, -10678.596 * FT], rtol=1e-6)
    np.testing.assert_allclose(np_(BR.velocity_mps), [-105.876 * FT, 0, -1.040 * FT], rtol=1e-4)
    np.testing.assert_allclose(np_(BR.acceleration_mps2), [0.6241 * FT, 0, -9.1044 * FT], rtol=1e-4)
    np.testing.assert_allclose(8 * float(BR.jerk_down_mps3), -0.01882677 * FT, rtol=1e-6)
    assert (float(BR.t_end_s), float(AP.t_end_s), float(PAD.lead_time_s), float(PAD.zoom_time_s),
            float(PAD.approach_ttf_increment_s)) == (62.0, 12.0, 2.2, 26.0, 110.0)


def test_braking_reference_brakes_at_ignition():
    """Why the starred jerk is 8 J_T: the reference cubic reaches the ignition speed VIGN while
    still braking; read as J_T it would top out below half of VIGN."""
    rt, vt, at = float(BR.position_m[2]), float(BR.velocity_mps[2]), float(BR.acceleration_mps2[2])
    j = float(BR.jerk_down_mps3)
    taus = np.linspace(-800, 0, 8001)
    v = vt + at * taus + j * taus ** 2 / 2
    i = int(np.argmax(v < F.A11_VIGN_M_PER_CS * 100))
    assert i > 0 and at + j * taus[i] < 0.0
    v8 = vt + at * taus + 8 * j * taus ** 2 / 2
    assert v8.max() < 0.5 * F.A11_VIGN_M_PER_CS * 100


def test_pdi_range_of_the_scenario_from_the_ignition_targets():
    import tomllib
    from importlib import resources

    data = tomllib.loads((resources.files("lemsim") / "scenarios" / "descent-flown.toml").read_text())
    d = data["initial"]["descent_orbit"]
    rs = 1_738_090.0
    x, z = rs + F.A11_RIGNX_M, -F.A11_RIGNZ_M
    ang_up = math.atan(z / x)                              # throttle-up point
    arc = 26.0 * 1690.256208 / math.hypot(x, z)            # ZOOMTIME at VIGN
    turn = 2.6617e-6 * (d["landing_time_s"] - 26.0) * math.cos(math.radians(d["site_latitude_deg"]))
    assert d["pdi_range_deg"] == pytest.approx(math.degrees(ang_up + arc - turn), abs=0.01)
    assert data["lgc"]["guidance_law"] == "flown"


# --- jit / vmap / jacfwd ---------------------------------------------------------------------------

def _nav(r, v, m=14_000.0):
    r = jnp.asarray(r); v = jnp.asarray(v)
    return D.NavInput(position_m=r, velocity_mps=v, gravity_mps2=D.lunar_gravity(r),
                      altitude_m=jnp.linalg.norm(r) - 1_738_090.0,
                      altitude_rate_mps=jnp.dot(r, v) / jnp.linalg.norm(r), mass_kg=jnp.asarray(m))


SITE = jnp.array([1_738_090.0, 0.0, 0.0])
DOWN = jnp.array([0.0, 0.0, 1.0])
W = jnp.array([0.0, 2.6617e-6, 0.0])


def _start(dz=0.0):
    ang = math.radians(14.0)
    r = 1_753_300.0 * jnp.array([math.cos(ang), 0.0, -math.sin(ang)]) + jnp.array([0.0, 0.0, dz])
    v = 1_694.0 * jnp.array([math.sin(ang), 0.0, math.cos(ang)])
    return r, v


def _fly(law, dz):
    targets = D.default_descent_targets()
    r, v = _start(dz)
    gs = F.select_initialize(law, targets, PAD, _nav(r, v), SITE, DOWN, W, 0.0)
    gs, out = F.select_cycle(law, targets, PAD, gs, _nav(r + 2 * v, v), 2.0)
    gs, out = F.select_cycle(law, targets, PAD, gs, _nav(r + 4 * v, v - 0.5), 2.0)
    return out.thrust_accel_cmd_mps2, out.tgo_s


def test_vmap_equals_one_by_one_and_both_laws_run():
    laws = jnp.array([0.0, 1.0, 0.0, 1.0])
    dzs = jnp.array([0.0, 0.0, 3000.0, 3000.0])
    batch = jax.jit(jax.vmap(_fly))(laws, dzs)
    one = [jax.jit(_fly)(l, d) for l, d in zip(laws, dzs)]
    for k in range(4):
        np.testing.assert_array_equal(np_(batch[0][k]), np_(one[k][0]))
        np.testing.assert_array_equal(np_(batch[1][k]), np_(one[k][1]))
    assert float(one[0][1]) != float(one[1][1])               # the laws differ
    assert 500.0 < float(one[1][1]) < 620.0                   # the flown braking TTF at PDI


def test_vmap_over_dispersed_pad_loads_equals_one_by_one():
    """The target sets are array leaves: a batch of dispersed pad loads flies like single runs."""
    targets = D.default_descent_targets()
    r, v = _start()

    def fly(rbrfg_down, leadtime):
        pad = replace(PAD, braking=replace(BR, position_m=BR.position_m.at[2].set(rbrfg_down)), lead_time_s=leadtime)
        gs = F.initialize_guidance(F.FlownTargets(pad, targets), _nav(r, v), SITE, DOWN, W, 0.0)
        gs, out = F.guidance_cycle(F.FlownTargets(pad, targets), gs, _nav(r + 30 * v, v - 10.0), 30.0)
        return out.thrust_accel_cmd_mps2, out.tgo_s

    downs = jnp.array([-3254.836061, -4000.0, -2500.0])
    leads = jnp.array([2.2, 0.0, 4.0])
    batch = jax.jit(jax.vmap(fly))(downs, leads)
    for k in range(3):
        one = jax.jit(fly)(downs[k], leads[k])
        np.testing.assert_array_equal(np_(batch[0][k]), np_(one[0]))
        np.testing.assert_array_equal(np_(batch[1][k]), np_(one[1]))
    # a target further uprange is reached sooner
    assert float(batch[1][1]) < float(batch[1][0]) < float(batch[1][2])


def test_jacfwd_through_the_flown_cycle_matches_finite_differences():
    f = jax.jit(lambda dz: _fly(1.0, dz)[1])
    d = float(jax.jacfwd(f)(0.0))
    fd = (float(f(50.0)) - float(f(-50.0))) / 100.0
    assert np.isfinite(d) and d == pytest.approx(fd, rel=1e-4)


def test_scenario_guidance_law_is_validated():
    import tomllib
    from importlib import resources

    from lemsim.sim import scenario

    data = tomllib.loads((resources.files("lemsim") / "scenarios" / "descent-flown.toml").read_text())
    with pytest.raises(scenario.ScenarioError, match="guidance_law"):
        scenario.parse(dict(data, lgc=dict(data["lgc"], guidance_law="1969")))
    assert scenario.parse(dict(data, lgc=dict(data["lgc"], guidance_law="seed"))).lgc.guidance_law == "seed"


# --- closed loop: the descent-flown scenario --------------------------------------------------------

A11 = {"throttle_recovery_s": 386.0, "high_gate_s": 507.0, "touchdown_s": 754.9, "high_gate_alt_ft": 7129.0}


@pytest.fixture(scope="module")
def flown():
    from lemsim.sim import scenario
    from lemsim.sim.run import RunConfig, run

    built = scenario.build(scenario.load("descent-flown"))
    assert float(built.params.lgc.guidance_law) == 1.0
    cfg = RunConfig(frames_per_record=40, records_per_chunk=50, duration_s=900.0)    # 2 s records
    s, reason, tel = run(built.params, built.state, cfg)
    t = np_(tel["time_s"]) - float(s.lgc.pdi_time_s)
    ph, thr = np_(tel["lgc.phase"]), np_(tel["lgc.throttle_command"])
    ftp = thr > 0.8
    down = np.nonzero(ftp[:-1] & ~ftp[1:] & (ph[1:] <= 2.0))[0] + 1
    i_hg = int(np.argmax(ph >= 2.0))
    fig = {"reason": reason, "t": t, "alt": np_(tel["true.altitude_m"]), "phase": ph,
           "recoveries": t[down], "high_gate_s": t[i_hg], "high_gate_alt_ft": np_(tel["true.altitude_m"])[i_hg] / FT,
           "touchdown_s": float(s.touchdown.time_s) - float(s.lgc.pdi_time_s), "td": s.touchdown,
           "prop_left_kg": float(np_(tel["dps.propellant_kg"])[-1]), "built": built, "state": s, "tel": tel}
    return fig


def test_flown_descent_lands_within_the_touchdown_bounds(flown):
    assert flown["reason"] == "touchdown"
    td, built = flown["td"], flown["built"]
    d = built.scenario.initial.descent_orbit
    pos = np_(td.position_s_m)
    lat, lon = math.asin(pos[2] / np.linalg.norm(pos)), math.atan2(pos[1], pos[0])
    lat0, lon0 = math.radians(d.site_latitude_deg), math.radians(d.site_longitude_deg)
    c = math.sin(lat) * math.sin(lat0) + math.cos(lat) * math.cos(lat0) * math.cos(lon - lon0)
    miss = math.acos(min(1.0, c)) * 1_738_090.0
    assert miss <= 200.0, miss
    assert float(td.vertical_speed_mps) <= 1.0
    assert float(td.horizontal_speed_mps) <= 0.5
    assert math.degrees(float(td.tilt_rad)) <= 5.0
    assert flown["prop_left_kg"] > 0.0
    ph = flown["phase"]
    assert np.all(np.diff(ph) >= 0.0) and {1.0, 2.0, 3.0, 4.0} <= set(ph.tolist())  # P63, P64, hover, sink


def test_flown_descent_profile(flown):
    """Altitude falls from PDI (never 50 ft above it), throttle recovery in braking, high gate
    within 3 % of Apollo 11's time."""
    alt = flown["alt"]
    assert alt.max() - alt[0] <= 50.0 * FT
    assert len(flown["recoveries"]) >= 1, flown["recoveries"]
    assert abs(flown["high_gate_s"] / A11["high_gate_s"] - 1.0) <= 0.03, flown["high_gate_s"]


def test_flown_descent_leaves_full_throttle_once(flown):
    """One throttle recovery: with the flown program's mixing (Luminary's 2-s updates from the
    crew's V57 at PDI + 340 s) the ΔH is removed at the full-throttle position, before the
    recovery, as on Apollo 11 (updates +340 s, recovery +386 s)."""
    assert len(flown["recoveries"]) == 1, flown["recoveries"]


def test_flown_high_gate_altitude(flown):
    assert abs(flown["high_gate_alt_ft"] / A11["high_gate_alt_ft"] - 1.0) <= 0.10, flown["high_gate_alt_ft"]


def test_flown_delta_h_at_first_lock_and_mixing(flown):
    """The default state-vector error gives |ΔH| of 1,500–4,000 ft at the first good radar
    altitude; the flown mixing brings it under 100 ft before the high gate (P64)."""
    tel = flown["tel"]
    good = np_(tel["lr.altitude_good"]) > 0.5
    dh = np_(tel["lr.delta_h_m"]) / FT
    first = int(np.argmax(good))
    assert good[first] and 1500.0 <= abs(dh[first]) <= 4000.0, dh[first]
    hg = int(np.argmax(flown["phase"] >= 2.0))
    before = [i for i in range(first, hg) if good[i]]
    assert before and abs(dh[before[-1]]) < 100.0, dh[before[-1]]


@pytest.mark.xfail(strict=True, reason=(
    "measured +400 s (Apollo 11 +386 s, +3.6 %; bound ±11.6 s): at the FTP the recovery time is set by the "
    "vehicle's thrust-to-mass ratio, ≈ 18–22 s per 1 % (measured: the engine's stop at 43,437 N instead of "
    "43,203 N, +0.54 %, moved it 412 → 400 s; a 1 % lighter LEM 400 → 382 s). The 14-s miss is ≈ 0.7 % of "
    "F/m, below what the figures fix (PDI mass = the post-DOI 15,150 kg [SP-4029], FTP thrust from FMAX "
    "[LGC]; LM-5's as-flown FTP thrust and PDI mass are not in REFERENCES); the ignition algorithm's "
    "KIGNX/KIGNV correction of the PDI point for the LGC's +1,250 ft, +0.8 m/s at throttle-up (≈ 0.02°, "
    "not built) gives ≈ 398 s. Not fitted (docs/descent_derivation.md §9.7)"))
def test_flown_throttle_recovery_time(flown):
    assert abs(flown["recoveries"][0] / A11["throttle_recovery_s"] - 1.0) <= 0.03, flown["recoveries"]


@pytest.mark.xfail(strict=True, reason=(
    "measured +720 s (Apollo 11 +754.9 s, −4.6 %; bound ±22.6 s): from 410 ft to touchdown we take 132 s "
    "(+588 → +720 s), Armstrong's manual P66 138 s (+617 → +754.9 s), so the P66 stand-in is not the cause; "
    "the LEM reaches 410 ft 29 s early because P63 ends early and low (high gate +496 s at 6,786 ft, "
    "Apollo 11 +507 s at 7,129 ft), the same thrust-to-mass sensitivity as the throttle recovery "
    "(docs/descent_derivation.md §9.7)"))
def test_flown_touchdown_time(flown):
    assert abs(flown["touchdown_s"] / A11["touchdown_s"] - 1.0) <= 0.03, flown["touchdown_s"]
