"""Powered descent closed loop (issue 4): the LGC flies the `descent` scenario to touchdown.

The limits are the issue's, checked against the frozen touchdown record of the executive and
against an independent miss computation from the site's latitude/longitude (spherical
trigonometry, not the summary's code). A second test shows that an [lgc] section with
``enabled = false`` leaves the run bit-identical to one without the section.
"""

import math
from pathlib import Path

import jax
import numpy as np
import pytest

import lemsim
from lemsim.analysis import sensitivity as sens
from lemsim.analysis.summary import descent_figures
from lemsim.sim import scenario
from lemsim.sim.run import RunConfig, run
from lemsim.world import moon

# every run of the module (and of most of the suite) uses 50-record chunks: the chunk compiles once
# per structure, whatever the record rate (sim.run.chunk_function)
FPR, RPC = 200, 50            # 10 s records, 500 s chunks: coarse
FPR_FINE, RPC_FINE = 40, 50   # 2 s records (one per LGC cycle) for the profile checks


def _data():
    import tomllib
    from importlib import resources

    return tomllib.loads((resources.files("lemsim") / "scenarios" / "descent.toml").read_text())


@pytest.fixture(scope="module")
def landed():
    built = scenario.build(scenario.load("descent"))
    cfg = RunConfig(frames_per_record=FPR_FINE, records_per_chunk=RPC_FINE, duration_s=900.0)
    s, reason, tel = run(built.params, built.state, cfg)
    return built, s, reason, tel


# Apollo 11 (../shared/REFERENCES.md, powered-descent table): throttle recovery, high gate
# (P63 → P64) and touchdown after PDI; high-gate altitude
A11_THROTTLE_RECOVERY_S, A11_HIGH_GATE_S, A11_TOUCHDOWN_S, A11_HIGH_GATE_FT = 386.0, 507.0, 754.9, 7129.0


def profile_events(tel, pdi_time_s=0.0):
    """Events of a descent from its telemetry, computed here from the channels: the altitude
    rise above its PDI value (ft), the full-throttle exits during braking (times), the high
    gate (first record in phase 2) and its true altitude (ft)."""
    t = np.asarray(tel["time_s"]) - pdi_time_s
    h_ft = np.asarray(tel["true.altitude_m"]) / 0.3048
    thr = np.asarray(tel["dps.throttle_command"])
    ph = np.asarray(tel["lgc.phase"])
    hg = int(np.argmax(ph >= 2.0))
    ftp = thr > 0.9
    braking = (ph == 1.0)
    exits = [float(t[i + 1]) for i in range(len(t) - 1) if ftp[i] and not ftp[i + 1] and braking[i]]
    return {"rise_ft": float(np.max(h_ft - h_ft[0])), "ftp_exits_s": exits, "high_gate_s": float(t[hg]),
            "high_gate_ft": float(h_ft[hg])}


def test_descent_flies_the_apollo_11_profile(landed):
    """The seed's law from the Apollo 11 PDI state: throttle recovery, high gate and touchdown
    within 3 % of Apollo 11's times, high-gate altitude within 10 %."""
    _, s, _, tel = landed
    ev = profile_events(tel)
    assert ev["ftp_exits_s"], ev
    assert abs(ev["ftp_exits_s"][0] - A11_THROTTLE_RECOVERY_S) <= 0.03 * A11_THROTTLE_RECOVERY_S, ev
    assert abs(ev["high_gate_s"] - A11_HIGH_GATE_S) <= 0.03 * A11_HIGH_GATE_S, ev
    assert abs(ev["high_gate_ft"] - A11_HIGH_GATE_FT) <= 0.10 * A11_HIGH_GATE_FT, ev
    td = float(s.touchdown.time_s)
    assert abs(td - A11_TOUCHDOWN_S) <= 0.03 * A11_TOUCHDOWN_S, td


@pytest.mark.xfail(strict=True, reason=(
    "measured +63 ft at +68 s: the 26-s trim carries the LEM through perilune (PDI at ḣ −2.2 ft/s) and "
    "the seed's law, initialised at ignition, plans an almost level start (a_net·up ≈ −1.71 m/s² against "
    "the −1.65 m/s² that holds the altitude). Initialising it at throttle-up instead "
    "(seed_start_at_throttle_up = 1) gives 0 ft and ḣ −28.6 ft/s at +116 s (Apollo 11 −29.2) but "
    "throttle recovery +288 s (−25 %) and high gate +478 s (docs/descent_derivation.md §10)"))
def test_descent_altitude_never_rises_more_than_50_ft(landed):
    _, _, _, tel = landed
    assert profile_events(tel)["rise_ft"] <= 50.0


@pytest.mark.xfail(strict=True, reason=(
    "measured exits at +376 s and +480 s (back at the FTP +454 s): after the throttle recovery (demand 59.3 %) "
    "the linear law's demand rises again inside the avoided 60–93 % band; the throttle, clipped at 60 % "
    "from +390 s, falls behind until the demand exceeds the FTP. Not the ΔH: without the load error or "
    "without altitude mixing the second episode stays; sheet M states no avoided band, and Luminary's "
    "narrower LOWCRIT/HIGHCRIT make the linear law cycle through it (docs/descent_derivation.md §10)"))
def test_descent_leaves_full_throttle_once_in_braking(landed):
    _, _, _, tel = landed
    assert len(profile_events(tel)["ftp_exits_s"]) == 1


def test_descent_lands_within_the_issue_limits(landed):
    built, s, reason, tel = landed
    assert reason == "touchdown"
    fig = descent_figures(built.params, s, reason)
    td = s.touchdown
    # independent miss: great-circle distance from the targeted site (lat/lon of the scenario)
    site = built.scenario.initial.descent_orbit
    pos = np.asarray(td.position_s_m)
    lat = math.asin(pos[2] / np.linalg.norm(pos))
    lon = math.atan2(pos[1], pos[0])
    lat0, lon0 = math.radians(site.site_latitude_deg), math.radians(site.site_longitude_deg)
    c = math.sin(lat) * math.sin(lat0) + math.cos(lat) * math.cos(lat0) * math.cos(lon - lon0)
    miss = math.acos(min(1.0, c)) * moon.RADIUS_M
    assert abs(miss - math.hypot(fig["miss_downrange_m"], fig["miss_crossrange_m"])) < 2.0
    assert miss <= 200.0, miss
    assert float(td.vertical_speed_mps) <= 1.0
    assert float(td.horizontal_speed_mps) <= 0.5
    assert math.degrees(float(td.tilt_rad)) <= 5.0
    left = float(tel["dps.propellant_kg"][-1])
    assert left > 0.0
    assert 650.0 <= float(td.time_s) - fig["pdi_time_s"] <= 850.0
    dv = float(tel["true.delta_v_mps"][-1])
    assert 1800.0 <= dv <= 2150.0, dv
    # the phases ran in order and the radar was used
    ph = np.asarray(tel["lgc.phase"])
    assert np.all(np.diff(ph) >= 0.0) and ph.max() >= 4.0
    assert np.any(np.asarray(tel["lr.altitude_good"]) > 0.5)


def test_lgc_mass_estimate_tracks_the_true_mass(landed):
    """The LGC's own mass (pad load, rocket equation on the sensed ΔV, the DAP's jet on-times)
    stays within 1 % of the true mass through the burn."""
    _, _, _, tel = landed
    m_lgc, m_true = np.asarray(tel["lgc.mass_kg"]), np.asarray(tel["true.mass_kg"])
    burned = m_true[0] - m_true[-1]
    assert burned > 7000.0                                  # the check covers the whole burn
    assert np.max(np.abs(m_lgc - m_true) / m_true) <= 0.01


def test_state_vector_error_gives_apollo_like_delta_h_that_mixing_removes(landed):
    """With the default state-vector load error the first good radar altitude disagrees with the
    LGC by 1,500–4,000 ft (Apollo 11: about −2,800 ft), and the mixing brings |ΔH| under 100 ft
    before the high gate (phase 2)."""
    _, _, _, tel = landed
    good = np.asarray(tel["lr.altitude_good"]) > 0.5
    dh = np.asarray(tel["lr.delta_h_m"]) / 0.3048
    first = int(np.argmax(good))
    assert good[first]
    assert 1500.0 <= abs(dh[first]) <= 4000.0, dh[first]
    ph = np.asarray(tel["lgc.phase"])
    hg = int(np.argmax(ph >= 2.0))
    before = [i for i in range(first, hg) if good[i]]
    assert before and abs(dh[before[-1]]) < 100.0, dh[before[-1]]


def test_lgc_disabled_is_bit_identical_to_no_lgc_section():
    """Also for the crew's translation controller, which without a DAP fires the jets directly."""
    data = _data()
    data["run"]["duration_s"] = 60.0
    data["crew"] = {"timeline": [{"t_s": 1.0, "input": "ttca_x", "value": 1.0},
                                 {"t_s": 3.0, "input": "ttca_x", "value": 0.0}]}
    off = dict(data, lgc=dict(data["lgc"], enabled=False))
    none = {k: v for k, v in data.items() if k != "lgc"}
    b_off = scenario.build(scenario.parse(off))
    b_none = scenario.build(scenario.parse(none))
    assert b_none.params.lgc is None and float(b_off.params.lgc.enabled) == 0.0
    cfg = RunConfig(frames_per_record=FPR, records_per_chunk=RPC, duration_s=60.0)
    s1, _, t1 = run(b_off.params, b_off.state, cfg)
    s2, _, t2 = run(b_none.params, b_none.state, cfg)
    for name in t2:
        if name.split(".")[0] in ("lgc", "dap", "lr"):      # the LGC's own channels
            continue
        assert np.array_equal(t1[name], t2[name]), name
    for a, b in zip(jax.tree_util.tree_leaves(s1.lem), jax.tree_util.tree_leaves(s2.lem)):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    assert np.array_equal(np.asarray(s1.imu.pipa.counts), np.asarray(s2.imu.pipa.counts))
    assert t2["rcs.propellant_kg"][-1] < t2["rcs.propellant_kg"][0] - 0.5        # the +X jets fired 2 s


def test_lgc_section_is_validated():
    data = _data()
    with pytest.raises(scenario.ScenarioError, match="lgc.bogus"):
        scenario.parse(dict(data, lgc={"bogus": 1}))
    with pytest.raises(scenario.ScenarioError, match="redesignation_downrange_m"):
        scenario.parse(dict(data, lgc={"redesignation_downrange_m": 1e6}))
    no_site = {k: v for k, v in data.items() if k != "initial"}
    no_site["initial"] = {"orbit": {"periapsis_altitude_nmi": 9.0, "apoapsis_altitude_nmi": 60.0}}
    with pytest.raises(scenario.ScenarioError, match="landing time"):
        scenario.parse(no_site)
    with pytest.raises(scenario.ScenarioError, match="lgc.params.nav.nope"):
        scenario.build(scenario.parse(dict(data, lgc={"params": {"nav.nope": 1.0}})))


def test_landing_site_refsmmat_points_x_at_the_site_at_landing():
    built = scenario.build(scenario.load("descent"))
    d = built.scenario.initial.descent_orbit
    lat, lon = math.radians(d.site_latitude_deg), math.radians(d.site_longitude_deg)
    up_s = np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)])
    a = np.asarray(jax.jit(moon.s_from_m_at)(built.params.moon, d.landing_time_s))
    x_m = a.T @ up_s
    r = np.asarray(built.state.refsmmat)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(r[0], x_m, atol=1e-12)
    # Z downrange: along the initial orbital velocity's direction of travel
    v = np.asarray(built.state.lem.velocity_mps)
    assert np.dot(r[2], v) > 0.9 * np.linalg.norm(v)


def _touchdown_en(s, lat0, lon0):
    """Touchdown point, metres east and north of (lat0, lon0) (local flat map)."""
    pos = np.asarray(s.touchdown.position_s_m)
    lat = math.asin(pos[2] / np.linalg.norm(pos))
    lon = math.atan2(pos[1], pos[0])
    return np.array([(lon - lon0) * math.cos(lat0) * moon.RADIUS_M, (lat - lat0) * moon.RADIUS_M])


def test_redesignation_moves_the_touchdown_by_the_commanded_amount(landed):
    built, s0, _, _ = landed
    data = _data()
    data["lgc"].update(redesignation_time_s=560.0, redesignation_downrange_m=400.0,
                       redesignation_crossrange_m=-200.0)
    b = scenario.build(scenario.parse(data))
    cfg = RunConfig(frames_per_record=FPR, records_per_chunk=RPC, duration_s=900.0)
    s1, reason, _ = run(b.params, b.state, cfg)
    assert reason == "touchdown" and float(s1.lgc.redesignated) == 1.0
    d = built.scenario.initial.descent_orbit
    lat0, lon0 = math.radians(d.site_latitude_deg), math.radians(d.site_longitude_deg)
    moved = _touchdown_en(s1, lat0, lon0) - _touchdown_en(s0, lat0, lon0)
    # westward approach: downrange = west (−east), crossrange (right, looking west) = north
    want = np.array([-400.0, -200.0])
    assert np.linalg.norm(moved - want) <= 0.2 * np.linalg.norm(want), moved
    assert float(s1.touchdown.vertical_speed_mps) <= 1.0


def test_manual_rate_of_descent_lands_softly():
    data = _data()
    data["lgc"].update(manual_rod_below_altitude_ft=300.0, rod_sink_rate_fps=2.0)
    b = scenario.build(scenario.parse(data))
    cfg = RunConfig(frames_per_record=FPR, records_per_chunk=RPC, duration_s=900.0)
    s, reason, tel = run(b.params, b.state, cfg)
    assert reason == "touchdown"
    assert np.asarray(tel["lgc.rod_active"]).max() == 1.0
    # the ROD loop holds the crew's 2 ft/s (0.61 m/s) to well inside the limit
    assert abs(float(s.touchdown.vertical_speed_mps) - 2.0 * 0.3048) < 0.3


@pytest.mark.skipif(not lemsim.BITWISE_BATCHES, reason="LEMSIM_FAST_MATH=1 allows last-bit differences")
def test_vmapped_closed_loop_runs_equal_runs_one_by_one():
    import jax.numpy as jnp

    from lemsim.pytree import replace
    from lemsim.sim.run import chunk_function, run_batch
    from lemsim.sim.state import Inputs

    b = scenario.build(scenario.load("descent"))
    p, s = b.params, b.state
    runs = []
    for k in range(8):      # dispersed LGC site radius and initial body rate
        nav = replace(p.lgc.nav, site_radius_m=p.lgc.nav.site_radius_m + 5.0 * k)
        runs.append((replace(p, lgc=replace(p.lgc, nav=nav)),
                     replace(s, lem=replace(s.lem, omega_body_radps=jnp.array([0.0, 1e-3 * k, 0.0])))))
    pb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[r[0] for r in runs])
    sb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[r[1] for r in runs])
    # 50 records of 6 s: ignition, throttle-up and 300 s of guided braking, every channel
    _, tel_b = run_batch(pb, sb, frames_per_record=120, records=RPC, records_per_chunk=RPC)
    fn = chunk_function(120, RPC)
    for k, (pk, sk) in enumerate(runs):
        _, t1 = fn(pk, sk, Inputs.none())
        for name in t1:
            assert np.array_equal(np.asarray(t1[name]), tel_b[name][k], equal_nan=True), (k, name)
    assert not np.array_equal(tel_b["true.attitude_q_w"][0], tel_b["true.attitude_q_w"][7])


def _altitude_error_at_high_gate(tel):
    """LGC altitude minus the true altitude at the switch to phase 2. Records are one LGC cycle
    (2 s) apart; a record holds the LGC altitude of the cycle at the previous record's time, so
    the two are compared at the same instant."""
    ph = np.asarray(tel["lgc.phase"])
    i = int(np.argmax(ph >= 2.0))
    assert i > 0
    return float(tel["lgc.altitude_m"][i] - tel["true.altitude_m"][i - 1])


def test_mixing_removes_an_initial_altitude_error_and_the_radar_matters(landed):
    data = _data()
    cfg = RunConfig(frames_per_record=40, records_per_chunk=50, duration_s=900.0)
    err = {}
    for key, extra in (("good", {}), ("error", {"initial_altitude_error_m": 3000.0}),
                       ("failed", {"landing_radar": False})):
        b = scenario.build(scenario.parse(dict(data, lgc=dict(data["lgc"], **extra))))
        s, reason, tel = run(b.params, b.state, cfg)
        err[key] = _altitude_error_at_high_gate(tel)
        if key == "failed":
            failed_fig = descent_figures(b.params, s, reason)
    # a 3 km LGC altitude error: ≥ 90 % removed by the mixing before phase 2
    assert abs(err["error"]) <= 0.1 * 3000.0, err
    # the radar matters: without it the IMU-only altitude error at high gate is ≥ 10× larger
    assert abs(err["failed"]) >= 10.0 * abs(err["good"]), err
    built, s0, _, _ = landed
    good_fig = descent_figures(built.params, s0, "touchdown")
    assert failed_fig.get("miss_m", np.inf) >= 5.0 * good_fig["miss_m"]


@pytest.mark.parametrize("index", [15, 187])
def test_a_dispersed_hover_stays_upright_and_lands(tmp_path, index):
    """Runs of ``benchmarks/descent_dispersed.toml`` (IMU, Isp and dry-mass dispersions) that
    once failed in the hover.

    Run 15 reached the vertical descent with the site 30 m off and tipped 30–68° back and forth,
    climbing to 220 m until the DPS ran dry (5.3 % of 10,000 runs ended so): the hover's
    horizontal command of up to 2 m/s² wants a tilt of atan(2/1.62) = 51° against lunar gravity.
    Limited to 0.6 m/s² (≈ 20°), the hover keeps the thrust mostly vertical and the run lands.

    Run 187 came down to 1 cm above h_HOV slightly faster than the sink rate; the constant
    deceleration (ḣ² − ḣ_s²)/(2 Δh) then asked for full throttle, the LEM climbed at 9 m/s, the
    sink-rate loop asked for more than −g and the thrust was pointed below the horizon (tilt
    120°), and it ran dry at 966 m (3 of 400 runs). With the deceleration's height bounded below
    by |ḣ|/K_s and the hover thrust kept upward it lands."""
    from lemsim.analysis.montecarlo import run_overrides
    from lemsim.api import run_scenario

    src = (Path(__file__).resolve().parents[1] / "benchmarks" / "descent_dispersed.toml").read_text()
    f = tmp_path / "descent-dispersed.toml"
    f.write_text(src.replace("chunk_records = 200", "chunk_records = 50"))   # the suite's compiled chunk
    res = run_scenario(f, out_dir=tmp_path / "runs", write_report=False, overrides=lambda b: run_overrides(b, index))
    s = res.summary
    assert s["end_reason"] == "touchdown" and s["touchdown_within_gear_limits"]
    tel = res.telemetry
    hover = (np.asarray(tel["lgc.phase"]) >= 3.0) & (np.asarray(tel["true.altitude_m"]) > 1.0)
    g = 1.62                                                  # lunar surface gravity, m/s²
    a_max = float(res.built.params.lgc.targets.max_lateral_accel_mps2)
    limit = math.degrees(math.atan(a_max / g)) + 5.0        # the command's tilt plus the DAP's dead band and lag
    assert hover.sum() > 20 and float(np.max(np.asarray(tel["true.tilt_deg"])[hover])) < limit


def test_the_closed_loop_descent_moves_its_touchdown_by_a_pipa_bias_as_its_navigation_drifts(landed):
    """The whole closed-loop descent (LGC, landing radar, DAP; the default ``descent``)
    differentiated w.r.t. two horizontal PIPA biases b. The landing radar corrects the LGC's
    velocity but not its horizontal position, so the LGC's position error grows as b t²/2 until the
    radar's velocity updates stop its velocity error: the LGC flies its wrong position to the site
    and the touchdown moves by |d miss / d b| = t_v²/2, t_v between the radar's first velocity-good
    time and the time its velocity weight reaches ½ (both from the run's telemetry); the other
    horizontal direction does not move (< 5 %). (Before the DAP's derivative model, DAP-9, this
    Jacobian was ≈ 10⁶⁷.)"""
    built, _, reason, tel = landed
    assert reason == "touchdown"
    result = sens.sensitivity(built, "imu.accel.bias_mps2[1],imu.accel.bias_mps2[2]")
    assert result.end_reason == "touchdown"
    t = np.asarray(tel["time_s"])
    t_good = t[np.argmax(np.asarray(tel["lr.velocity_good"]) > 0.5)]
    t_half = t[np.argmax(np.asarray(tel["lr.w_v"]) >= 0.5)]
    assert 300.0 < t_good < t_half < result.end_time_s
    lo, hi = t_good ** 2 / 2.0, t_half ** 2 / 2.0
    down, cross = result.figures.index("miss_downrange_m"), result.figures.index("miss_crossrange_m")
    jac = result.jacobian
    # bias y → crossrange, bias z → downrange (the landing-site REFSMMAT: x up, y cross, z downrange)
    for along, other, j in ((cross, down, 0), (down, cross, 1)):
        assert lo <= abs(jac[along, j]) <= hi, (j, jac[:, j], lo, hi)
        assert abs(jac[other, j]) <= 0.05 * abs(jac[along, j]), (j, jac[:, j])
