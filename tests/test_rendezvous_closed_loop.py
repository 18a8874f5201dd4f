"""Rendezvous closed loop (issue 12): the LGC's program 3 flies the ascent stage from
intercept burnout to station-keeping beside the CSM through the rendezvous radar, the 9-state
estimator, midcourse and terminal guidance, the DAP and the RCS (`rendezvous`); program 3
starts by itself after a mode-(a) ascent cut-off (`ascent-intercept`); a vmapped batch of
dispersed runs equals the runs one by one.

End figures are computed here from the true LEM and CSM states in the telemetry with NumPy;
the uncorrected miss from SciPy two-body integrations of the initial states."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import lemsim
from lemsim.analysis.summary import summarize
from lemsim.lgc import rendezvous as rdv
from lemsim.pytree import replace
from lemsim.sim import scenario
from lemsim.sim.run import RunConfig, chunk_function, run, run_batch
from lemsim.sim.state import Inputs

FPR = 66                            # 6.6 s records at 10 Hz: the 3,300 s run is 10 chunks of 50


@pytest.fixture(scope="module")
def flown():
    b = scenario.build(scenario.load("rendezvous"))
    cfg = RunConfig(frames_per_record=FPR, records_per_chunk=50, duration_s=b.config.duration_s,
                    stop_on_touchdown=False)
    s, reason, tel = run(b.params, b.state, cfg)
    return b, s, reason, {k: np.asarray(v) for k, v in tel.items()}


def _vec(tel, name, k=-1):
    return np.array([tel[f"{name}_{a}_{'m' if 'position' in name else 'mps'}"][k] for a in "xyz"])


def _two_body(r, v, t, mu):
    f = lambda _, y: np.concatenate([y[3:], -mu * y[:3] / np.linalg.norm(y[:3]) ** 3])  # noqa: E731
    sol = solve_ivp(f, (0.0, t), np.concatenate([r, v]), rtol=1e-11, atol=1e-6)
    return sol.y[:3, -1]


def test_rendezvous_ends_station_keeping_with_rcs_left(flown):
    b, s, reason, tel = flown
    r, v = _vec(tel, "true.position"), _vec(tel, "true.velocity")
    cr, cv = _vec(tel, "csm.position"), _vec(tel, "csm.velocity")
    rho, rho_dot = cr - r, cv - v
    rng = np.linalg.norm(rho)
    rate = rho @ rho_dot / rng
    assert rng <= 150.0, rng
    assert abs(rate) <= 0.3, rate
    assert np.linalg.norm(rho_dot) <= 0.3
    assert tel["rcs.propellant_kg"][-1] > 100.0
    summ = summarize("rendezvous", "", reason, tel, b.params, s)
    assert abs(summ["final_range_m"] - rng) < 1e-6 and abs(summ["final_range_rate_mps"] - rate) < 1e-9
    assert summ["rcs_propellant_left_kg"] == pytest.approx(tel["rcs.propellant_kg"][-1])
    # the burns' sensed ΔV is the vehicle's non-gravitational ΔV less the attitude jets' share
    dv_true = tel["true.delta_v_mps"][-1]
    assert 0.85 * dv_true <= summ["rendezvous_delta_v_mps"] <= 1.001 * dv_true
    # without corrections the burnout error misses the CSM at T_I by kilometres
    mu = float(b.params.mu_m3ps2)
    t_i = 2840.0
    miss = np.linalg.norm(_two_body(np.asarray(b.state.lem.position_m), np.asarray(b.state.lem.velocity_mps), t_i, mu)
                          - _two_body(np.asarray(b.state.csm.position_m), np.asarray(b.state.csm.velocity_mps), t_i, mu))
    assert miss > 3_000.0, miss


def test_the_sensitivity_reads_the_rendezvous_end_figures_where_the_summary_does(flown):
    """``lemsim sensitivity rendezvous``'s figures (``analysis.sensitivity.figures``, in jnp, from
    the records it keeps) at the flown run: the final range, range rate and relative speed are
    NumPy's from the true LEM and CSM states of the last record, the burns' Δv and the RCS left
    the summary's; the run has no touchdown or cut-off figures."""
    from lemsim.analysis import sensitivity as sens

    b, s, reason, tel = flown
    tel = {**tel, "dps.flow_kgps": np.zeros(len(tel["time_s"]))}
    idx, have = sens.figure_records(b.params, s, tel, reason)
    f = np.asarray(sens.figures(b.params, s, sens.pick_records(tel, idx), sens.record_constants(tel, idx, reason),
                                False))
    got = {name: float(x) for name, x, ok in zip(sens.FIGURES, f, have) if ok}
    r, v = _vec(tel, "true.position"), _vec(tel, "true.velocity")
    rho, rho_dot = _vec(tel, "csm.position") - r, _vec(tel, "csm.velocity") - v
    rng = np.linalg.norm(rho)
    assert got["final_range_m"] == pytest.approx(rng, rel=1e-12)
    assert got["final_range_rate_mps"] == pytest.approx(rho @ rho_dot / rng, rel=1e-9, abs=1e-12)
    assert got["final_relative_speed_mps"] == pytest.approx(np.linalg.norm(rho_dot), rel=1e-9)
    summ = summarize("rendezvous", "", reason, tel, b.params, s)
    for k in ("rendezvous_delta_v_mps", "rcs_propellant_left_kg", "periapsis_altitude_m", "apoapsis_altitude_m"):
        assert got[k] == pytest.approx(summ[k], rel=1e-9), k
    assert not any(k.startswith(("touchdown_", "cutoff_", "miss_")) for k in got), sorted(got)


def test_corrections_midcourse_times_gates_once_each_and_braking(flown):
    b, s, _, tel = flown
    rs = s.lgc.rendezvous
    n = int(rs.n_log)
    t = np.asarray(rs.log_t_s)[:n]
    cmd = np.asarray(rs.log_dv_cmd_mps)[:n]
    sensed = np.asarray(rs.log_dv_mps)[:n]
    pr = b.params.lgc.rendezvous
    delays = np.asarray(pr.correction_delays_s)
    # midcourse at t_cor after the start (t = 0), then one burn per gate, then braking
    np.testing.assert_allclose(t[:2], delays[:2], atol=1e-9)
    gates = np.asarray(pr.gates_m)
    trec = tel["time_s"]
    back = int(round(30.0 / (trec[1] - trec[0])))                      # records in 30 s
    for j, g in enumerate(gates):
        k = int(np.searchsorted(trec, t[2 + j]))
        assert tel["csm.range_m"][k] <= g * 1.02                           # at or inside the gate
        assert tel["csm.range_m"][max(k - back, 0)] > g * 0.9               # and not long after it
    assert n >= 2 + len(gates) + 1                                      # braking (station-keeping after)
    assert float(rs.stage) == rdv.STAGE_STATIONKEEP
    # each correction delivered about its V_G (the PIPAs' sensed |ΔV| against |V_G| at the
    # decision: the turn onto V_G takes 20–40 s, in which a gate's V_G to its fixed T_I grows)
    np.testing.assert_allclose(sensed[:5], cmd[:5], rtol=0.25)
    # the LGC's estimate at the end is metres off the truth and inside its 3σ (×1.5 margin)
    for a in "xyz":
        assert abs(tel[f"rdv.error_position_{a}_m"][-1]) <= 1.5 * tel[f"rdv.sigma3_position_{a}_m"][-1] + 1.0
        assert abs(tel[f"rdv.error_velocity_{a}_mps"][-1]) <= 1.5 * tel[f"rdv.sigma3_velocity_{a}_mps"][-1] + 0.02
    assert int(rs.n_obs) >= 45                                           # 60-s observations, most good


#: the rendezvous radar's range bias σ in benchmarks/rendezvous_dispersed.toml, and the sweep's runs over ±2 σ
RANGE_BIAS_SIGMA_M, RANGE_BIAS_RUNS = 20.0, 9
#: |derivative − the runs' slope| allowed per σ. Measured (session 21): final range −22.6 m against
#: the runs' −23.9 ± 0.4 (without TG-4d −45.1), range rate −0.0114 against −0.0070 ± 0.0014 m/s
#: (with the braking's first pulse moved but its last pulses' derivative dropped where an attitude
#: pulse outlasts them on a jet: +0.17), RCS left −0.04 against −0.18 ± 0.21 kg (with the braking's
#: Y and Z pulses moved too, their moment about the CG in the derivative: −1.26)
RANGE_BIAS_TOL = {"final_range_m": 4.0, "final_range_rate_mps": 0.006, "rcs_propellant_left_kg": 0.8}


def test_the_final_ranges_derivative_is_the_runs_slope_across_the_gates_cycles(flown):
    """TG-4d: the final range, range rate and RCS left per σ of the rendezvous radar's range bias — the
    whole-run jvp (`lemsim sensitivity`) against the least-squares slope of 9 single runs over
    ±2 σ, across which each gate's burn and the braking start a 2-s cycle or more apart. The gates
    act at the first cycle inside them: without TG-4d's mean shift of each burn's start and T_I the
    derivative held the cycles and gave twice the runs' slope of the final range; and where an
    attitude pulse outlasts a burn's last pulses on a jet, the burn's derivative must still reach
    the jet (`lgc.computer._dap_cycle`), or the braking's end leaves a range rate the runs do not
    have (docs/performance.md, session 21)."""
    import dataclasses

    from lemsim.analysis import sensitivity as sens
    from lemsim.analysis.derivative_check import moved

    b = flown[0]
    cfg = RunConfig(frames_per_record=FPR, records_per_chunk=50, duration_s=b.config.duration_s,
                    stop_on_touchdown=False)
    built = dataclasses.replace(b, config=cfg)
    res = sens.sensitivity(built, "rendezvous_radar.range_bias_m")
    w = sens.parse_wrt("rendezvous_radar.range_bias_m", b.params, b.state)[0]
    moves = np.linspace(-2.0, 2.0, RANGE_BIAS_RUNS) * RANGE_BIAS_SIGMA_M
    rows, starts = [], []
    for d in moves:
        p, s = moved(built, w, d)
        fs, rs, ts = run(p, s, cfg)
        rows.append(summarize("rendezvous", "", rs, ts, p, fs))
        starts.append(np.asarray(fs.lgc.rendezvous.log_t_s)[2:6])          # the three gates, the braking
    starts = np.array(starts)
    assert np.all(starts.max(0) - starts.min(0) >= 2.0), starts           # each moved a cycle or more
    for f, tol in RANGE_BIAS_TOL.items():
        y = np.array([r[f] for r in rows])
        slope = np.polyfit(moves, y, 1)[0] * RANGE_BIAS_SIGMA_M
        d = res.jacobian[res.figures.index(f), 0] * RANGE_BIAS_SIGMA_M
        assert abs(d - slope) <= tol, (f, d, slope)


def test_program3_starts_by_itself_after_the_mode_a_cutoff():
    b = scenario.build(scenario.load("ascent-intercept"))
    cfg = RunConfig(frames_per_record=20, records_per_chunk=50, duration_s=560.0, stop_on_touchdown=False)
    s, _, tel = run(b.params, b.state, cfg)
    t_cut = float(s.lgc.ascent.cutoff_time_s)
    stage = np.asarray(tel["rdv.stage"])
    t = np.asarray(tel["time_s"])
    delay = float(b.params.lgc.rendezvous.start_delay_s)
    assert np.all(stage[t <= t_cut + delay - 2.0] == 0.0)
    assert np.all(stage[t >= t_cut + delay + 2.0] == 1.0)
    assert float(s.lgc.rendezvous.start_s) == pytest.approx(t_cut + delay, abs=2.0)
    assert np.asarray(tel["rr.data_good"])[-1] == 1.0                  # the RR has locked on the CSM


@pytest.mark.skipif(not lemsim.BITWISE_BATCHES, reason="LEMSIM_FAST_MATH=1 allows last-bit differences")
def test_dispersed_rendezvous_under_vmap_equal_runs_one_by_one():
    b = scenario.build(scenario.load("rendezvous"))
    p, s = b.params, b.state
    runs = []
    for k in range(8):         # RR biases, noise seeds and the LGC's E(t₀) dispersed
        # np.float64, not a Python float: a weakly typed leaf would compile the single run again
        rr = replace(p.rendezvous_radar, range_bias_m=jnp.asarray(np.float64(5.0 * (k - 4.0))),
                     shaft_bias_rad=jnp.asarray(np.float64(2e-4 * k)))
        lp = replace(p.lgc, rendezvous=replace(p.lgc.rendezvous,
                                               sigma_position_m=p.lgc.rendezvous.sigma_position_m * (1 + 0.1 * k)))
        sk = replace(s, key=jnp.asarray(np.array([0, 17 + k], dtype=np.uint32)))
        runs.append((replace(p, rendezvous_radar=rr, lgc=lp), sk))
    pb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[r[0] for r in runs])
    sb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[r[1] for r in runs])
    fpr, rec = 16, 50                # 80 s: the lock and the first observation
    _, tel_b = run_batch(pb, sb, frames_per_record=fpr, records=rec, records_per_chunk=rec)
    fn = chunk_function(fpr, rec)
    for k, (pk, sk) in enumerate(runs):
        _, t1 = fn(pk, sk, Inputs.none())
        for name in t1:
            a, c = np.asarray(t1[name]), tel_b[name][k]
            assert np.array_equal(a, c, equal_nan=True), (k, name)
    assert tel_b["rdv.observations"][0, -1] >= 1.0
    assert not np.array_equal(tel_b["rdv.error_position_x_m"][0], tel_b["rdv.error_position_x_m"][7])


def test_rendezvous_tpi_spends_the_apollo_11_tpi_delta_v():
    """`rendezvous-tpi`: the first correction (TPI, at the start) delivers a Δv within 15 % of
    Apollo 11's 25.3 ft/s, and after it the LEM coasts (SciPy two-body) onto the CSM at T_I."""
    b = scenario.build(scenario.load("rendezvous-tpi"))
    cfg = RunConfig(frames_per_record=20, records_per_chunk=50, duration_s=100.0, stop_on_touchdown=False)
    s, _, tel = run(b.params, b.state, cfg)
    rs = s.lgc.rendezvous
    assert int(rs.n_log) == 1 and float(rs.log_t_s[0]) == 0.0
    dv_fps = float(rs.log_dv_mps[0]) / 0.3048
    assert abs(dv_fps - 25.3) <= 0.15 * 25.3, dv_fps
    # after the burn the LEM coasts onto the CSM at T_I (two-body, SciPy): miss ≪ the 60 km range
    mu = float(b.params.mu_m3ps2)
    t_i = float(b.params.lgc.rendezvous.intercept_time_s)
    t_end = float(tel["time_s"][-1])
    r, v = _vec(tel, "true.position"), _vec(tel, "true.velocity")
    cr, cv = _vec(tel, "csm.position"), _vec(tel, "csm.velocity")
    miss = np.linalg.norm(_two_body(r, v, t_i - t_end, mu) - _two_body(cr, cv, t_i - t_end, mu))
    assert miss < 1_500.0, miss
