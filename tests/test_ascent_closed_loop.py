"""Lunar ascent closed loop (issue 11, sheet N): the LGC's ascent program flies the ascent stage
from Tranquility Base to orbit (`ascent`, mode (b)), onto a conic to the CSM (`ascent-intercept`,
mode (a)), and from an ABORT STAGE in the powered descent (`abort-stage`).

Every figure is computed here from the true position and velocity in the telemetry with NumPy
(two-body energy and angular momentum, SciPy integration of the conics), and compared with the
issue's limits and Apollo 11's flown figures (../shared/REFERENCES.md: burn 434.9 s, Δv
6,070.1 ft/s, the P12 targets 60,000 ft, +19.5 ft/s, 5,509.5 ft/s). One compile serves every
run in the module (the same chunk shape, the same pytree structure).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import lemsim
from lemsim.analysis.summary import summarize
from lemsim.pytree import replace
from lemsim.sim import scenario
from lemsim.sim.run import RunConfig, chunk_function, run, run_batch
from lemsim.sim.state import Inputs
from lemsim.world import moon

FT, NMI = 0.3048, 1852.0
FPR, RPC = 20, 50                  # 1 s records, 50 s chunks (one compile for the module)
A11_BURN_S, A11_DV_FPS = 434.9, 6070.1
TARGET_H_FT, TARGET_HDOT_FPS, TARGET_VH_FPS = 60_000.0, 19.5, 5_509.5


def _fly(name, duration_s, lgc=None):
    """Build a built-in scenario (``lgc``: fields of its [lgc] section changed) and fly it."""
    scn = scenario.load(name)
    if lgc is not None:
        scn = scn.model_copy(update={"lgc": scn.lgc.model_copy(update=lgc)})
    b = scenario.build(scn)
    cfg = RunConfig(frames_per_record=FPR, records_per_chunk=RPC, duration_s=duration_s, stop_on_touchdown=False)
    s, reason, tel = run(b.params, b.state, cfg)
    return b, s, reason, tel


@pytest.fixture(scope="module")
def ascent():
    return _fly("ascent", 450.0)


@pytest.fixture(scope="module")
def intercept():
    return _fly("ascent-intercept", 500.0)         # lift-off at the window centre (≈ 32 s)


def _rv(tel, k):
    r = np.array([tel[f"true.position_{a}_m"][k] for a in "xyz"])
    v = np.array([tel[f"true.velocity_{a}_mps"][k] for a in "xyz"])
    return r, v


def _cutoff_record(tel, channel="aps.thrust_n"):
    """The first record after the engine's thrust has tailed off below 1 N (it was on before)."""
    thrust = np.asarray(tel[channel])
    on = np.nonzero(thrust > 1000.0)[0]
    assert on.size, "the APS never fired"
    after = np.nonzero((np.arange(len(thrust)) > on[-1]) & (thrust < 1.0))[0]
    assert after.size, "no cut-off within the run"
    return int(on[0]), int(on[-1]), int(after[0])


def _orbit(r, v, mu):
    """Two-body apsides from energy and angular momentum (NumPy, independent of lgc/conics)."""
    rn, v2 = np.linalg.norm(r), v @ v
    a = 1.0 / (2.0 / rn - v2 / mu)
    h = np.linalg.norm(np.cross(r, v))
    e = math.sqrt(max(0.0, 1.0 - h * h / (mu * a)))
    return a * (1.0 - e), a * (1.0 + e)


def test_ascent_cuts_off_on_the_insertion_targets(ascent):
    """Cut-off within 3 ft/s of the targeted horizontal speed and radial rate, within 500 ft of
    the targeted altitude; perilune above 8 nmi."""
    b, _, _, tel = ascent
    _, _, k = _cutoff_record(tel)
    r, v = _rv(tel, k)
    up = r / np.linalg.norm(r)
    hdot = v @ up
    vh = np.linalg.norm(v - hdot * up)
    h = np.linalg.norm(r) - moon.RADIUS_M
    assert abs(vh / FT - TARGET_VH_FPS) <= 3.0, vh / FT
    assert abs(hdot / FT - TARGET_HDOT_FPS) <= 3.0, hdot / FT
    assert abs(h / FT - TARGET_H_FT) <= 500.0, h / FT
    rp, _ = _orbit(r, v, float(b.params.mu_m3ps2))
    assert rp - moon.RADIUS_M > 8.0 * NMI, (rp - moon.RADIUS_M) / NMI


def test_ascent_burn_time_and_delta_v_are_apollo_11s(ascent):
    """Lift-off to cut-off and the burn's |F/m| dt within 3 % of Apollo 11's 434.9 s and 6,070 ft/s;
    the descent stage stays on the surface (the mass drops to the ascent stage's at staging)."""
    b, _, _, tel = ascent
    i_on, i_last, k = _cutoff_record(tel)
    t = np.asarray(tel["time_s"])
    burn = t[i_last] - t[i_on] + 1.0           # 1 s records: the last full-thrust record's second
    assert abs(burn - A11_BURN_S) <= 0.03 * A11_BURN_S, burn
    dv = (tel["true.delta_v_mps"][k] - tel["true.delta_v_mps"][i_on - 1]) / FT
    assert abs(dv - A11_DV_FPS) <= 0.03 * A11_DV_FPS, dv
    m = np.asarray(tel["true.mass_kg"])
    ascent_kg = float(b.params.mass.ascent_dry_kg) + 5238.0 * 0.45359237 + 633.0 * 0.45359237
    assert abs(m[i_on] - ascent_kg) < 10.0, (m[i_on], ascent_kg)      # lift-off mass: the ascent stage
    assert m[i_on - 1] > ascent_kg + 2000.0                            # before: both stages


def test_ascent_summary_reports_the_cutoff(ascent):
    b, s, reason, tel = ascent
    out = summarize("ascent", b.scenario.epoch_utc, reason, tel, b.params, s)
    _, _, k = _cutoff_record(tel)
    r, v = _rv(tel, k + 1)
    up = r / np.linalg.norm(r)
    for key in ("liftoff_time_s", "cutoff_time_s", "burn_time_s", "cutoff_altitude_m", "cutoff_horizontal_speed_mps",
                "cutoff_radial_speed_mps", "insertion_apoapsis_altitude_m", "insertion_periapsis_altitude_m",
                "aps_propellant_left_kg", "delta_v_mps"):
        assert key in out, key
    assert abs(out["liftoff_time_s"] - 10.0) <= 1.0
    assert abs(out["cutoff_radial_speed_mps"] - v @ up) < 0.05          # within a second of coast
    rp, ra = _orbit(r, v, float(b.params.mu_m3ps2))
    assert abs(out["insertion_periapsis_altitude_m"] - (rp - moon.RADIUS_M)) < 50.0
    assert abs(out["insertion_apoapsis_altitude_m"] - (ra - moon.RADIUS_M)) < 200.0


def _two_body(r, v, dt, mu):
    f = lambda _, x: np.concatenate([x[3:], -mu * x[:3] / np.linalg.norm(x[:3]) ** 3])  # noqa: E731
    sol = solve_ivp(f, (0.0, dt), np.concatenate([r, v]), method="DOP853", rtol=1e-12, atol=1e-6)
    return sol.y[:3, -1]


def test_direct_ascent_conic_meets_the_csm_at_the_intercept_time(intercept):
    """Mode (a) with perfect navigation: the cut-off conic (integrated here) passes within 500 m
    of the CSM (its epoch state integrated here) at T_I."""
    b, s, _, tel = intercept
    _, _, k = _cutoff_record(tel)
    r, v = _rv(tel, k)
    mu = float(b.params.mu_m3ps2)
    t_i = float(s.lgc.ascent.planned_intercept_s)           # from the pre-launch window
    assert float(s.lgc.ascent.prelaunch.ok) == 1.0 and math.isfinite(t_i)
    r_lem = _two_body(r, v, t_i - float(tel["time_s"][k]), mu)
    c = b.state.csm
    r_csm = _two_body(np.asarray(c.epoch_position_m), np.asarray(c.epoch_velocity_mps), t_i, mu)
    miss = float(np.linalg.norm(r_lem - r_csm))
    assert miss <= 500.0, miss
    assert np.all(np.asarray(tel["lgc.ascent_lambert_valid"])[k - 100:k] == 1.0)
    out = summarize("ascent-intercept", b.scenario.epoch_utc, "end time", tel, b.params, s)
    assert abs(out["intercept_miss_m"] - miss) < 50.0


def test_a_great_circle_ascent_two_hours_after_landing_meets_the_csm_in_its_own_plane():
    """The CSM's track 0.3° north of the site and great-circle steering (N-PL6 case II): the
    window opens an orbit later, at ≈ 7,100 s. On the pad the LGC holds its state vector as the
    site turning with the Moon and its DAP holds the LEM as it stands, so no jet fires (SFC-4):
    dead-reckoned, its altitude had read −30 km by then, and the DAP, holding an inertial attitude
    against the ground, had emptied the RCS, so the lift-off tumbled. The ascent flies the pre-launch's plane (the site and the CSM at
    intercept: its cut-off orbit's normal within 0.01° of that plane's, 0.3° from the CSM's —
    it had flown the CSM's) and its conic (integrated here) meets the CSM within 500 m at T_I."""
    scn = scenario.load("ascent-intercept")
    sp = scn.csm.site_pass.model_copy(update={"latitude_deg": 0.67408 + 0.3})
    lgc = scn.lgc.model_copy(update={"params": {**scn.lgc.params, "ascent.prelaunch.steering": 1.0}})
    b = scenario.build(scn.model_copy(update={"csm": scn.csm.model_copy(update={"site_pass": sp}), "lgc": lgc}))
    cfg = RunConfig(frames_per_record=FPR, records_per_chunk=RPC, duration_s=7700.0, stop_on_touchdown=False)
    s, _, tel = run(b.params, b.state, cfg)
    pre = s.lgc.ascent.prelaunch
    t_lo, t_i = float(s.lgc.ascent.planned_liftoff_s), float(s.lgc.ascent.planned_intercept_s)
    assert float(pre.ok) == 1.0 and 6000.0 < t_lo < 7300.0
    i_on, _, k = _cutoff_record(tel)
    t = np.asarray(tel["time_s"])
    pad = t < t_lo
    assert np.max(np.abs(np.asarray(tel["lgc.altitude_m"])[pad])) < 1.0
    assert np.all(np.asarray(tel["rcs.propellant_kg"])[pad] == tel["rcs.propellant_kg"][0])
    r, v = _rv(tel, k)
    h = np.cross(r, v) / np.linalg.norm(np.cross(r, v))
    n_gc, n_csm = np.asarray(pre.plane_normal), np.asarray(b.params.lgc.ascent.plane_normal_m)
    deg = lambda a, b_: math.degrees(math.acos(np.clip(a @ b_ / np.linalg.norm(b_), -1.0, 1.0)))  # noqa: E731
    assert deg(h, n_gc) < 0.01 and deg(h, n_csm) > 0.25, (deg(h, n_gc), deg(h, n_csm))
    mu = float(b.params.mu_m3ps2)
    r_lem = _two_body(r, v, t_i - float(t[k]), mu)
    c = b.state.csm
    r_csm = _two_body(np.asarray(c.epoch_position_m), np.asarray(c.epoch_velocity_mps), t_i, mu)
    assert np.linalg.norm(r_lem - r_csm) <= 500.0


def test_the_sensitivitys_intercept_figures_are_the_summarys(intercept):
    """``lemsim sensitivity ascent-intercept``'s figures (``analysis.sensitivity.figures``, in jnp,
    at the records ``figure_records`` picks) at the flown mode-(a) run: the intercept miss is
    within 50 m of the SciPy conics' and the summary's to 1e-9, as are the cut-off figures."""
    from lemsim.analysis import sensitivity as sens

    b, s, reason, tel = intercept
    tel = {**{k: np.asarray(v) for k, v in tel.items()}, "dps.flow_kgps": np.zeros(len(tel["time_s"]))}
    idx, have = sens.figure_records(b.params, s, tel, reason)
    f = np.asarray(sens.figures(b.params, s, sens.pick_records(tel, idx), sens.record_constants(tel, idx, reason),
                                False))
    got = {name: float(x) for name, x, ok in zip(sens.FIGURES, f, have) if ok}
    out = summarize("ascent-intercept", b.scenario.epoch_utc, reason, tel, b.params, s)
    for k in sens.ASCENT_FIGURES:
        assert got[k] == pytest.approx(out[k], rel=1e-9, abs=1e-6), k
    _, _, k = _cutoff_record(tel)
    r, v = _rv(tel, k)
    mu = float(b.params.mu_m3ps2)
    t_i = float(s.lgc.ascent.planned_intercept_s)
    c = b.state.csm
    miss = np.linalg.norm(_two_body(r, v, t_i - float(tel["time_s"][k]), mu)
                          - _two_body(np.asarray(c.epoch_position_m), np.asarray(c.epoch_velocity_mps), t_i, mu))
    assert abs(got["intercept_miss_m"] - miss) < 50.0, (got["intercept_miss_m"], miss)


def test_abort_stage_reaches_orbit():
    """ABORT STAGE at PDI + 400 s: the LGC stages at its next cycle, the APS burns, and the ascent
    stage's orbit (two-body, from its final state) has its perilune above 30,000 ft."""
    b, s, _, tel = _fly("abort-stage", 800.0)
    t = np.asarray(tel["time_s"])
    staged_at = t[np.argmax(np.asarray(tel["lgc.stage_command"]) > 0.5)]
    assert 400.0 < staged_at <= 403.0, staged_at
    assert float(s.staged) == 1.0
    assert np.asarray(tel["true.altitude_m"]).min() > 3000.0          # never back to the surface
    r, v = _rv(tel, -1)
    rp, _ = _orbit(r, v, float(b.params.mu_m3ps2))
    assert (rp - moon.RADIUS_M) / FT > 30_000.0, (rp - moon.RADIUS_M) / FT
    assert float(s.lgc.ascent.phase) == 4.0                            # cut off by the LGC


def test_abort_on_the_dps_reaches_a_safe_orbit():
    """ABORT (continue on the DPS) at PDI + 60 s of the Apollo 11 descent (the `abort-stage`
    scenario with ABORT instead of ABORT STAGE): at its next cycle the LGC leaves the descent
    guidance for ascent guidance in mode (b) on the DPS at the FTP, never stages, cuts the DPS off
    itself, and the LEM's orbit (two-body, from its state after cut-off) has its perilune above
    the issue's 30,000 ft abort bound, with the insertion targets met as in the `ascent` check
    (the speeds within 3 ft/s; 60,000 ft within 500 ft by the LGC's navigation)."""
    b, s, _, tel = _fly("abort-stage", 300.0, lgc={"abort_stage_time_s": None, "abort_time_s": 60.0})
    t = np.asarray(tel["time_s"])
    phase = np.asarray(tel["lgc.ascent_phase"])
    started = t[np.argmax(phase > 0.5)]
    assert 60.0 < started <= 63.0, started
    assert np.all(np.asarray(tel["lgc.ascent_engine"])[phase > 0.5] == 2.0)      # the DPS
    assert float(s.staged) == 0.0 and np.all(np.asarray(tel["lgc.stage_command"]) == 0.0)
    assert float(s.lgc.ascent.phase) == 4.0                                        # cut off by the LGC
    _, _, k = _cutoff_record(tel, "dps.thrust_n")
    r, v = _rv(tel, k)
    rp, _ = _orbit(r, v, float(b.params.mu_m3ps2))
    assert (rp - moon.RADIUS_M) / FT > 30_000.0, (rp - moon.RADIUS_M) / FT
    up = r / np.linalg.norm(r)
    hdot = v @ up
    assert abs(np.linalg.norm(v - hdot * up) / FT - TARGET_VH_FPS) <= 3.0
    assert abs(hdot / FT - TARGET_HDOT_FPS) <= 3.0
    # the altitude the LGC flew to is its own: the scenario loads its state vector 600 m high
    # (no radar update before PDI + 310 s), so the true altitude is lower by that
    h_true = np.linalg.norm(r) - moon.RADIUS_M
    h_lgc = float(tel["lgc.altitude_m"][k])
    assert abs(h_lgc / FT - TARGET_H_FT) <= 500.0, h_lgc / FT
    load = b.scenario.lgc.state_vector_error.radial_m
    assert abs(h_lgc - h_true - load) <= 100.0, (h_lgc - h_true, load)


@pytest.mark.skipif(not lemsim.BITWISE_BATCHES, reason="LEMSIM_FAST_MATH=1 allows last-bit differences")
def test_dispersed_ascents_under_vmap_equal_runs_one_by_one():
    b = scenario.build(scenario.load("ascent"))
    p, s = b.params, b.state
    runs = []
    # dispersed APS thrust, ascent-stage dry mass and LGC pad-loaded thrust; the last three
    # members lift off 15 s and 30 s late and after the window, so the ascent program's cycle and
    # frame branches (members.any_member) run with members idle beside ones that fly
    delays = [0.0] * 5 + [15.0, 30.0, 100.0]
    for k in range(8):
        pr = replace(p.propulsion, aps_thrust_n=p.propulsion.aps_thrust_n * (1.0 + 0.004 * (k - 4)))
        ms = replace(p.mass, ascent_dry_kg=p.mass.ascent_dry_kg + 10.0 * k)
        asc = replace(p.lgc.ascent, aps_thrust_n=p.lgc.ascent.aps_thrust_n * (1.0 - 0.002 * k),
                      ignition_time_s=p.lgc.ascent.ignition_time_s + delays[k])
        runs.append((replace(p, propulsion=pr, mass=ms, lgc=replace(p.lgc, ascent=asc)), s))
    pb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[r[0] for r in runs])
    sb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[r[1] for r in runs])
    # 50 records of 1 s: lift-off, the vertical rise, the pitch-over and 30 s of steering
    _, tel_b = run_batch(pb, sb, frames_per_record=FPR, records=RPC, records_per_chunk=RPC)
    fn = chunk_function(FPR, RPC)
    for k, (pk, sk) in enumerate(runs):
        _, t1 = fn(pk, sk, Inputs.none())
        for name in t1:
            a, c = np.asarray(t1[name]), tel_b[name][k]
            assert np.array_equal(a, c, equal_nan=True), (k, name, int(np.argmax(a != c)))
    assert not np.array_equal(tel_b["true.altitude_m"][0], tel_b["true.altitude_m"][7])
    assert tel_b["true.altitude_m"][0, -1] > 600.0                     # they flew (≈ 2,900 ft at 40 s)
    h = tel_b["true.altitude_m"]
    t_i = float(p.lgc.ascent.ignition_time_s)
    up = lambda k: int(np.argmax(h[k] - h[k, 0] > 1.0))   # noqa: E731  first record 1 m up
    # each lifts off at the first 2-s LGC cycle at or after its own ignition time
    assert 15 <= up(5) - up(0) < 17 and 30 <= up(6) - up(0) < 32, (up(0), up(5), up(6))
    assert t_i + 100.0 > RPC and np.ptp(h[7]) < 0.01      # still on the pad, the program idle


def test_a_monte_carlo_of_ascents_gives_each_run_its_own_cutoff_figures():
    """The Monte Carlo's rows are the summaries of the runs' own records: the ascent's cut-off
    figures read the position and velocity series at the cut-off record (``SUMMARY_CHANNELS``),
    so a batch of dispersed ascents — some cut off before the end time, one still burning —
    must give each run the row it gets flown alone (the batch records only the rows' channels,
    ``montecarlo.RECORDED_CHANNELS``; the runs alone record every channel)."""
    from lemsim.analysis import montecarlo as mc

    scn = scenario.load("ascent")
    data = scn.model_dump(mode="json", exclude_none=True)
    data["dispersions"] = {"seed": 3, "params": {
        "propulsion.aps_thrust_n": {"dist": "normal", "sigma": 60.0},
        "mass.ascent_dry_kg": {"dist": "uniform", "half_width": 40.0},
        "lgc.ascent.aps_thrust_n": {"dist": "normal", "sigma": 30.0},
        "lgc.ascent.ignition_time_s": {"dist": "uniform", "low": 10.0, "high": 60.0}}}
    built = scenario.build(scenario.parse(data))
    rows = mc.run_indices(built, range(8), pad_to=8).rows
    cut = [r for r in rows if "cutoff_altitude_m" in r]
    assert 0 < len(cut) < 8, [r["params.lgc.ascent.ignition_time_s"] for r in rows]     # cut off and still burning
    late = max(rows, key=lambda r: r["params.lgc.ascent.ignition_time_s"])
    for r in (cut[0], cut[-1], late):
        b = mc.run_overrides(built, r["index"])
        s, reason, tel = run(b.params, b.state, b.config)
        alone = mc.row_of(summarize("ascent", b.scenario.epoch_utc, reason, tel, b.params, s), r["index"],
                          {k: [v] for k, v in mc.drawn_columns(built, r["index"]).items()}, 0, reason)
        assert mc.rows_equal(alone, r), (r["index"], mc.row_differences(alone, r))
    for r in cut:                                  # within the insertion targets' reach
        assert abs(r["cutoff_altitude_m"] - TARGET_H_FT * FT) < 300.0, r
    # an ascent is not a landing: its runs succeed by flying to the end time (none crashed,
    # ran dry or went non-finite), and the statistics say so
    st = mc.statistics(rows, mc.success_goal(built.config.stop_on_touchdown))
    assert st["success"] == "end time" and st["successes"] == 8 and st["failed_runs"] == [], st


def test_aps_tail_off_impulse_is_f_tau():
    """The APS response over frames: from full thrust after the off command the frame means sum
    to the closed-form tail-off impulse F τ (exponential decay), and the build-up from rest
    reaches 1 − e^(−t/τ)."""
    from lemsim.vehicle.propulsion import PropulsionParams, aps_thrust_response

    pp = PropulsionParams.default()
    tau, dt = float(pp.aps_response_s), 0.05
    level, impulse = jnp.asarray(1.0), 0.0
    for _ in range(400):
        level, mean = aps_thrust_response(pp, level, 0.0, dt)
        impulse += float(mean) * dt
    assert abs(impulse - tau) < 1e-9
    level = jnp.asarray(0.0)
    for _ in range(10):
        level, _ = aps_thrust_response(pp, level, 1.0, dt)
    assert abs(float(level) - (1.0 - math.exp(-0.5 / tau))) < 1e-12


#: (variable, step) of the ascent sensitivity test, and the loop's own scatter of each checked
#: figure: the largest change of four runs with every variable moved by 1e-6 of its step
#: (`lemsim sensitivity ascent --check`, measured: 0.025 s, 0.13 kg, 0.016 m/s), doubled
ASCENT_STEPS = [("propulsion.aps_exhaust_velocity_mps", 10.0), ("mass.ascent_dry_kg", 20.0),
                ("propulsion.aps_thrust_n", 100.0)]
# the loop's own scatter: four runs at ~1e-6 of the steps (session 18: 8.5 m of periapsis, 74 m of
# apoapsis, 0.025 m/s of radial speed). The apoapsis's derivative is within that of the runs since
# the DAP's derivative model (DAP-9) has the sampled loop's gains; its mean slope across guidance
# cycles is the next test's (+0.40 m per N of APS thrust against the 100 runs' fit, +0.35; +0.06
# before the hold's and the feed-forward's models, −2.5 with ω = 1.5 rad/s).
ASCENT_SCATTER = {"cutoff_time_s": 0.05, "aps_propellant_left_kg": 0.25, "burn_delta_v_mps": 0.03,
                  "insertion_apoapsis_altitude_m": 74.0}


@pytest.fixture(scope="module")
def ascent_jacobian(ascent):
    """(built, `lemsim sensitivity` of the ascent w.r.t. ``ASCENT_STEPS``' variables)."""
    import dataclasses

    from lemsim.analysis import sensitivity as sens

    b0 = ascent[0]
    built = dataclasses.replace(b0, config=RunConfig(frames_per_record=FPR, records_per_chunk=RPC, duration_s=450.0,
                                                     stop_on_touchdown=False))
    return built, sens.sensitivity(built, ",".join(n for n, _ in ASCENT_STEPS))


def test_ascent_sensitivity_of_the_cutoff_against_runs_at_plus_minus_a_step(ascent, ascent_jacobian):
    """`lemsim sensitivity ascent`: the whole-run Jacobian of the ascent's cut-off figures
    (forward mode through the closed loop; the LGC's cut-off signal is scheduled at a continuous
    time, N-47/N-51) against central differences of single runs' summaries, for the APS exhaust
    velocity, the ascent stage's dry mass and the APS thrust; the nominal figures are the
    summary's. The cut-off altitude's derivative follows the cut-off record (two-body ḣ × δt_cut):
    less that, it is the runs' slope at a fixed record."""
    from lemsim.analysis import sensitivity as sens
    from lemsim.analysis.derivative_check import moved

    b0, s0, reason0, tel0 = ascent
    built, res = ascent_jacobian
    base = summarize("ascent", b0.scenario.epoch_utc, reason0, tel0, b0.params, s0)
    for f in ("cutoff_time_s", "cutoff_altitude_m", "cutoff_horizontal_speed_mps", "cutoff_radial_speed_mps",
              "insertion_apoapsis_altitude_m", "insertion_periapsis_altitude_m", "burn_delta_v_mps",
              "aps_propellant_left_kg"):
        assert res.values[res.figures.index(f)] == pytest.approx(base[f], rel=1e-9, abs=1e-9), f
    assert not np.isfinite(res.values[res.figures.index("touchdown_time_s")])     # an ascent has no touchdown
    wrt = sens.parse_wrt(",".join(n for n, _ in ASCENT_STEPS), built.params, built.state)
    for j, (w, (_, h)) in enumerate(zip(wrt, ASCENT_STEPS)):
        side = []
        for sign in (-1.0, 1.0):
            p, s = moved(built, w, sign * h)
            fs, rs, ts = run(p, s, built.config)
            side.append(summarize("ascent", "", rs, ts, p, fs))
        for f, tol in ASCENT_SCATTER.items():
            half = 0.5 * (side[1][f] - side[0][f])
            d = res.jacobian[res.figures.index(f), j] * h
            assert abs(d - half) <= 0.05 * abs(half) + tol, (w.name, f, d, half)
        assert abs(res.jacobian[res.figures.index("cutoff_time_s"), j] * h) > 0.25       # the cut-off moved
        if j == 0:                # the cut-off stays within its record over ±10 m/s (measured)
            vr = base["cutoff_radial_speed_mps"]
            d_alt = (res.jacobian[res.figures.index("cutoff_altitude_m"), j]
                     - vr * res.jacobian[res.figures.index("cutoff_time_s"), j]) * h
            half = 0.5 * (side[1]["cutoff_altitude_m"] - side[0]["cutoff_altitude_m"])
            assert abs(d_alt - half) <= 0.05 * abs(half) + 0.5, (d_alt, half)


#: the APS thrust's σ in benchmarks/ascent_dispersed.toml, and the sweep's runs over ±2 σ
APS_THRUST_SIGMA_N, SWEEP_RUNS = 100.0, 21
#: |derivative − the runs' mean slope| allowed per σ: four to six of the slope's standard errors
#: at 21 runs (the loop's scatter about the fit, measured: 0.005 m/s, 1.6 m, 4.9 m). Measured:
#: derivative +0.012 m/s, −1.8 m, +39 m against the sweep's −0.007, +4.0, +25 (the 100-run Monte
#: Carlo's fit: +0.004, +0.8, +35); before the hold's and the feed-forward's models −0.067, +24,
#: +6; with the feed-forward's alone +0.10, −29, +161
SWEEP_TOL = {"cutoff_radial_speed_mps": 0.03, "insertion_periapsis_altitude_m": 8.0,
             "insertion_apoapsis_altitude_m": 20.0}


def test_the_insertion_orbits_derivative_is_the_runs_mean_slope_across_guidance_cycles(ascent_jacobian):
    """The cut-off radial speed, insertion periapsis and apoapsis per σ of APS thrust: the
    derivative against the least-squares slope of 21 single runs over ±2 σ, which move the cut-off
    over three 2-s guidance cycles. Across them each figure is a sawtooth of one cycle's period —
    the (T_GO)min hold (N-50) begins at the first cycle with T_GO < 4 s and so lasts 2 to 4 s — and
    the derivative must give the mean slope, not a tooth's: `lgc.ascent.hold_direction` moves the
    hold's start with T_GO on average, and the DAP's feed-forward follows the APS's tail-off
    (DAP-8, `lgc.computer.aps_thrust_model`), without which the cut-off's attitude transient put
    0.19 m/s per σ into the derivative's radial speed (docs/performance.md, session 20)."""
    from lemsim.analysis import sensitivity as sens
    from lemsim.analysis.derivative_check import moved

    built, res = ascent_jacobian
    w = sens.parse_wrt("propulsion.aps_thrust_n", built.params, built.state)[0]
    j = [n for n, _ in ASCENT_STEPS].index("propulsion.aps_thrust_n")
    moves = np.linspace(-2.0, 2.0, SWEEP_RUNS) * APS_THRUST_SIGMA_N
    rows = []
    for d in moves:
        p, s = moved(built, w, d)
        fs, rs, ts = run(p, s, built.config)
        rows.append(summarize("ascent", "", rs, ts, p, fs))
    span = rows[0]["cutoff_time_s"] - rows[-1]["cutoff_time_s"]
    assert span > 3 * 2.0                          # the sweep crosses three guidance cycles
    for f, tol in SWEEP_TOL.items():
        y = np.array([r[f] for r in rows])
        slope = np.polyfit(moves, y, 1)[0] * APS_THRUST_SIGMA_N
        d = res.jacobian[res.figures.index(f), j] * APS_THRUST_SIGMA_N
        assert abs(d - slope) <= tol, (f, d, slope)


def test_the_lgcs_aps_thrust_model_is_the_engines_thrust_through_the_tail_off(ascent):
    """DAP-8's feed-forward assumes the APS thrust of ``lgc.aps_thrust_model``: the LGC's command
    through the pad's first-order response. With the pad's thrust and tail-off the engine's own,
    it is the engine's thrust at every record of the ascent (the build-up and the tail-off
    included), where the command alone is 1.6 kN off in the record after the cut-off."""
    b, _, _, tel = ascent
    f_pad = float(b.params.lgc.ascent.aps_thrust_n)
    engine = np.asarray(tel["aps.thrust_n"])
    model = np.asarray(tel["lgc.aps_thrust_model"]) * f_pad
    command = np.asarray(tel["lgc.aps_command"]) * f_pad
    assert np.max(np.abs(model - engine)) <= 1e-6 * f_pad
    assert np.max(np.abs(command - engine)) > 0.05 * f_pad          # the tail-off's first record
