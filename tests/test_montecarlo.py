"""Monte Carlo: dispersion draws against closed forms, per-run reproducibility, end reasons of
each batch member against an independent integration, reruns equal to their rows, Dask equal to
the local run, and the gear verdict."""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from mc_scenarios import hop  # noqa: E402

from lemsim.analysis import montecarlo as mc  # noqa: E402
from lemsim.analysis.summary import GEAR_LIMITS, end_reason, gear_verdict  # noqa: E402
from lemsim.sim import dispersions as disp  # noqa: E402
from lemsim.sim import scenario  # noqa: E402
from lemsim.units import FT  # noqa: E402

#: the hop's dispersions: throttle about 0.5 (soft and hard touchdowns), a quarter of the runs
#: with 3 kg of DPS propellant (propellant out), some with an absurd rated thrust (non-finite)
HOP_DISPERSIONS = {
    "seed": 11,
    "params": {"sequencer.throttle[0]": {"dist": "normal", "sigma": 0.05},
               "propulsion.dps_rated_thrust_n": {"dist": "bernoulli", "probability": 0.15, "value": 1e300}},
    "state": {"lem.dps_propellant_kg": {"dist": "bernoulli", "probability": 0.25, "value": 3.0}},
}
RUNS = 10


def _build(data):
    return scenario.build(scenario.parse(data))


# --- the draws --------------------------------------------------------------------------------


def _phi(x):
    return np.exp(-0.5 * x * x) / math.sqrt(2.0 * math.pi)


def _Phi(x):
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


def test_draws_match_their_closed_forms_and_depend_on_the_run_index_only():
    base = _build(hop())
    dry = float(base.params.mass.descent_dry_kg)
    asc = float(base.params.mass.ascent_dry_kg)
    lag = float(base.params.propulsion.dps_lag_s)
    isp_c = float(base.params.propulsion.dps_exhaust_velocity_mps)
    d = {"seed": 5, "params": {
        "propulsion.dps_exhaust_velocity_mps": {"dist": "normal", "sigma": 20.0},
        "mass.descent_dry_kg": {"dist": "truncated_normal", "sigma": 50.0, "low": dry - 30.0, "high": dry + 80.0},
        "mass.ascent_dry_kg": {"dist": "uniform", "low": asc - 10.0, "high": asc + 30.0},
        "propulsion.dps_lag_s": {"dist": "bernoulli", "probability": 0.3, "value": 0.5},
        "imu.accel.bias_mps2": {"dist": "uniform", "half_width": [1e-4, 2e-4, 3e-4]},
    }}
    built = _build(hop(dispersions=d))
    plan = disp.plan(built)
    n = 20_000
    cols = plan.columns(plan.draws(range(n))[0])
    se = lambda sd: 4.5 * sd / math.sqrt(n)  # noqa: E731   (4.5 standard errors)
    x = cols["params.propulsion.dps_exhaust_velocity_mps"]
    assert abs(x.mean() - isp_c) < se(20.0) and abs(x.std() - 20.0) < 4.5 * 20.0 / math.sqrt(2 * n)
    # truncated normal: mean μ + σ (φ(α) − φ(β)) / Z, variance σ² [1 + (αφ(α) − βφ(β))/Z − ((φ(α) − φ(β))/Z)²]
    a, b = -30.0 / 50.0, 80.0 / 50.0
    z = _Phi(b) - _Phi(a)
    m_tn = dry + 50.0 * (_phi(a) - _phi(b)) / z
    v_tn = 50.0 ** 2 * (1.0 + (a * _phi(a) - b * _phi(b)) / z - ((_phi(a) - _phi(b)) / z) ** 2)
    x = cols["params.mass.descent_dry_kg"]
    assert x.min() >= dry - 30.0 and x.max() <= dry + 80.0
    assert abs(x.mean() - m_tn) < se(math.sqrt(v_tn)) and abs(x.var() / v_tn - 1.0) < 0.05
    x = cols["params.mass.ascent_dry_kg"]
    assert x.min() >= asc - 10.0 and x.max() <= asc + 30.0
    assert abs(x.mean() - (asc + 10.0)) < se(40.0 / math.sqrt(12)) and abs(x.var() / (40.0 ** 2 / 12) - 1) < 0.05
    x = cols["params.propulsion.dps_lag_s"]
    assert set(np.unique(x)) == {lag, 0.5}
    assert abs(np.mean(x == 0.5) - 0.3) < se(math.sqrt(0.3 * 0.7))
    for k, hw in enumerate([1e-4, 2e-4, 3e-4]):
        x = cols[f"params.imu.accel.bias_mps2[{k}]"]
        nominal = float(np.asarray(built.params.imu.accel.bias_mps2)[k])
        assert np.all(np.abs(x - nominal) <= hw) and abs(x.std() - hw / math.sqrt(3)) < 0.05 * hw
    # run i's draw is the same in any batch, and untouched by another dispersion in the table
    some = [0, 7, 4_321, 19_999]
    alone = plan.columns(plan.draws(some)[0])
    d2 = {"seed": 5, "params": dict(d["params"], **{"propulsion.dps_min_throttle": {"dist": "normal", "sigma": 0.01}})}
    plan2 = disp.plan(_build(hop(dispersions=d2)))
    other = plan2.columns(plan2.draws(some[::-1])[0])
    for name, col in cols.items():
        assert np.array_equal(col[some], alone[name]), name
        assert np.array_equal(col[some], other[name][::-1]), name
    # a different seed draws differently
    d3 = dict(d, seed=6)
    plan3 = disp.plan(_build(hop(dispersions=d3)))
    assert not np.array_equal(plan3.columns(plan3.draws(some)[0])["params.mass.ascent_dry_kg"],
                              alone["params.mass.ascent_dry_kg"])


def test_a_random_event_time_and_a_dispersed_event_slot():
    ev = [{"at_s": 5.0, "set": {"propulsion.dps_lag_s": 0.3}}, {"at_s": 8.0, "set": {"propulsion.dps_min_throttle": 0.2}}]
    d = {"params": {"events.at_s[1]": {"dist": "uniform", "low": 2.0, "high": 6.0},
                    "propulsion.dps_lag_s": {"dist": "uniform", "low": 0.1, "high": 0.15}}}
    built = _build(hop(dispersions=d, events=ev))
    plan = disp.plan(built)
    values, _ = plan.draws(range(400))
    at = np.asarray(values[("params", "events.at_s")])
    assert np.all(at[:, 0] == 5.0) and at[:, 1].min() >= 2.0 and at[:, 1].max() <= 6.0
    assert abs(at[:, 1].mean() - 4.0) < 4.5 * (4.0 / math.sqrt(12)) / math.sqrt(400)
    # the lag is an event slot: its carried starting value is the drawn lag, not the nominal
    slots = built.params.events.slots
    k = slots.index("propulsion.dps_lag_s")
    carried = np.asarray(values[("state", "switches.values")])[:, k]
    assert np.array_equal(carried, np.asarray(values[("params", "propulsion.dps_lag_s")]))
    assert carried.min() >= 0.1 and carried.max() <= 0.15


def test_a_malfunction_with_a_probability_fails_all_its_leaves_together():
    d = {"malfunctions": {"rcs-jet-01-failed-off": 0.4, "rcs-jet-02-failed-off": 0.1}}
    built = _build(hop(dispersions=d))
    plan = disp.plan(built)
    n = 2000
    values, _ = plan.draws(range(n))
    cols = plan.columns(values)
    jets = np.asarray(values[("params", "propulsion.rcs_jet_enabled")])
    for k, name, prob in ((0, "rcs-jet-01-failed-off", 0.4), (1, "rcs-jet-02-failed-off", 0.1)):
        hit = cols[f"malfunction.{name}"] > 0.5
        assert abs(hit.mean() - prob) < 4.5 * math.sqrt(prob * (1 - prob) / n)
        assert np.all(jets[hit, k] == 0.0) and np.all(jets[~hit, k] == 1.0)
    assert np.all(jets[:, 2:] == 1.0)
    # independent draws: both failed in about 4 % of the runs
    both = (cols["malfunction.rcs-jet-01-failed-off"] > 0.5) & (cols["malfunction.rcs-jet-02-failed-off"] > 0.5)
    assert abs(both.mean() - 0.04) < 4.5 * math.sqrt(0.04 * 0.96 / n)
    with pytest.raises(scenario.ScenarioError, match="dispersions.malfunctions.rcs-jet-1-failed-off.*did you mean"):
        _build(hop(dispersions={"malfunctions": {"rcs-jet-1-failed-off": 0.1}}))


@pytest.mark.parametrize("table, entry, message", [
    ("params", {"propulsion.dps_isp": {"dist": "normal", "sigma": 1.0}}, "did you mean"),
    ("params", {"imu.accel.bias_mps2": {"dist": "normal", "sigma": [1.0, 2.0]}}, "has 2 values"),
    ("params", {"dt_s": {"dist": "normal", "sigma": 1e-3}}, "shared by every run"),
    ("params", {"imu.accel.bias_mps2[5]": {"dist": "normal", "sigma": 1.0}}, "outside the leaf"),
    ("state", {"frame": {"dist": "normal", "sigma": 1.0}}, "shared"),
    ("state", {"lem.velocity": {"dist": "normal", "sigma": 1.0}}, "lem.velocity_mps"),
    # low = 0.5 s for a lag of 0.2 s with σ 1 ms: a window 300σ out, which erf's sampler would fill
    # with the largest float
    ("params", {"propulsion.dps_lag_s": {"dist": "truncated_normal", "sigma": 1e-3, "low": 0.5}}, "holds 0.0e+00"),
    ("params", {"imu.accel.bias_mps2": {"dist": "truncated_normal", "sigma": [1e-4, 1e-4, 1e-5],
                                        "high": [1.0, 1.0, -1e-4]}}, "(element 2)"),
    # one value dispersed twice: the second would draw about the first (σ √2) into the same column
    ("params", {"imu.accel.bias_mps2": {"dist": "normal", "sigma": 1e-4},
                "imu.accel.bias_mps2[2]": {"dist": "normal", "sigma": 1e-4}}, "already does"),
    ("params", {"imu.accel.bias_mps2[1]": {"dist": "normal", "sigma": 1e-4},
                "imu.accel.bias_mps2": {"dist": "uniform", "half_width": 1e-4}}, "already does"),
])
def test_a_bad_dispersion_path_is_refused_naming_the_field(table, entry, message):
    with pytest.raises(scenario.ScenarioError) as info:
        _build(hop(dispersions={table: entry}))
    assert f"dispersions.{table}." in str(info.value) and message in str(info.value)


@pytest.mark.parametrize("dist, message", [
    ({"dist": "normal"}, "needs sigma"),
    ({"dist": "normal", "sigma": -1.0}, "≥ 0"),
    ({"dist": "uniform", "low": 1.0}, "low and high, or half_width"),
    ({"dist": "truncated_normal", "sigma": 1.0}, "low, high or both"),
    ({"dist": "bernoulli", "probability": 1.5}, "less than or equal to 1"),
    ({"dist": "normal", "sigma": 1.0, "probability": 0.5}, "not used by"),
    ({"dist": "gamma", "sigma": 1.0}, "dist"),
])
def test_a_bad_distribution_is_refused_naming_the_field(dist, message):
    with pytest.raises(scenario.ScenarioError) as info:
        scenario.parse(hop(dispersions={"params": {"propulsion.dps_lag_s": dist}}))
    assert "dispersions.params.propulsion.dps_lag_s" in str(info.value) and message in str(info.value)


# --- the gear verdict ---------------------------------------------------------------------------


def test_gear_verdict_uses_the_design_limits():
    ok = {"touchdown_vertical_speed_mps": 9.9 * FT, "touchdown_horizontal_speed_mps": 3.9 * FT,
          "touchdown_tilt_deg": 11.9}
    assert gear_verdict(ok) == [] and end_reason("touchdown", ok) == "touchdown"
    assert GEAR_LIMITS["touchdown_vertical_speed_mps"] == pytest.approx(3.048)
    assert GEAR_LIMITS["touchdown_horizontal_speed_mps"] == pytest.approx(1.2192)
    for k, v in (("touchdown_vertical_speed_mps", 10.1 * FT), ("touchdown_horizontal_speed_mps", 4.1 * FT),
                 ("touchdown_tilt_deg", 12.1)):
        bad = dict(ok, **{k: v})
        assert gear_verdict(bad) == [k] and end_reason("touchdown", bad) == "crash"
    assert gear_verdict({}) is None and end_reason("DPS propellant out", ok) == "DPS propellant out"
    # a whole mission flies on past its landing to the end time and keeps the landing's figures:
    # a hard landing there is a crash too; a run with no touchdown (NaN figures, none at all) is not
    hard = dict(ok, touchdown_vertical_speed_mps=15.0 * FT)
    assert end_reason("end time", hard) == "crash" and end_reason("end time", ok) == "end time"
    assert end_reason("end time", {k: math.nan for k in ok}) == "end time" and end_reason("end time", {}) == "end time"
    assert end_reason("non-finite", hard) == "non-finite"


def test_the_reports_interval_ellipse_and_footprint_say_what_they_draw(tmp_path):
    from matplotlib.path import Path as Polygon

    from lemsim.analysis import lincov, mc_report

    # Wilson at 0 and N successes: exactly 0 and 1 at the open end, the closed form at the other
    z = 1.959963984540054
    assert mc.wilson_interval(0, 40) == (0.0, pytest.approx(z * z / (40 + z * z)))
    assert mc.wilson_interval(40, 40) == (pytest.approx(40 / (40 + z * z)), 1.0)
    # the drawn 3σ curve holds 1 − exp(−9/2) = 98.9 % of a normal sample (not 99.7 %), as labelled
    rng = np.random.default_rng(3)
    cov = np.array([[40.0, -25.0], [-25.0, 30.0]])
    xy = rng.multivariate_normal([5.0, -2.0], cov, 400_000)
    inside = Polygon(mc.ellipse_points([5.0, -2.0], cov, 3.0, n=2001)).contains_points(xy).mean()
    assert mc.ELLIPSE_COVERAGE == pytest.approx(0.98889, abs=1e-5)
    assert abs(inside - mc.ELLIPSE_COVERAGE) < 4.5 * math.sqrt(0.0111 * 0.9889 / xy.shape[0])
    # a mission's rows succeed by "end time": the footprint draws them (and a crash), and the
    # map's centre is their mean even at latitude 0
    built = _build(hop())
    rows = [{"index": i, "end_reason": why, "touchdown_latitude_deg": 0.0, "touchdown_longitude_deg": lon}
            for i, (why, lon) in enumerate([("end time", 0.01), ("end time", 0.03), ("crash", 0.02),
                                            ("DPS propellant out", 0.02)])]
    _, info = mc_report.footprint(rows, built, tmp_path, goal="end time")
    assert info["footprint_points"] == {"end time": 2, "crash": 1, "DPS propellant out": 1}
    assert lincov.reference_of(built, rows) == (0.0, pytest.approx(0.02))


# --- batches ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    out = tmp_path_factory.mktemp("mc")
    scn = scenario.parse(hop(dispersions=HOP_DISPERSIONS))
    folder, rows = mc.montecarlo(scn, RUNS, out, batch=RUNS // 2, telemetry_stride=5)
    return scn, folder, rows


def _vertical_fall(h0, v0, thrust_n, lag_s, mass_kg, c_mps, g, t_end, dt=1e-3):
    """Independent 1-D integration of the hop: thrust along the vertical with the first-order
    throttle lag from 0, mass flow F/c, gravity g; returns (t, v_down) at h = 0 (interpolated),
    or None when it is still flying at ``t_end``."""
    t, h, v, m, f = 0.0, h0, v0, mass_kg, 0.0
    while h > 0.0:
        if t > t_end:
            return None
        def acc(f_, m_):
            return f_ / m_ - g
        f_mid = thrust_n + (f - thrust_n) * math.exp(-0.5 * dt / lag_s)
        f_end = thrust_n + (f - thrust_n) * math.exp(-dt / lag_s)
        k1v, k1h = acc(f, m), v
        k2v, k2h = acc(f_mid, m - 0.5 * dt * f_mid / c_mps), v + 0.5 * dt * k1v
        k3v, k3h = k2v, v + 0.5 * dt * k2v
        k4v, k4h = acc(f_end, m - dt * f_end / c_mps), v + dt * k3v
        h_new = h + dt / 6 * (k1h + 2 * k2h + 2 * k3h + k4h)
        v_new = v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        m -= dt * 0.5 * (f + f_end) / c_mps
        if h_new <= 0.0:
            frac = h / (h - h_new)
            return t + frac * dt, -(v + frac * (v_new - v))
        t, h, v, f = t + dt, h_new, v_new, f_end
    return t, -v


def test_each_member_ends_for_its_own_reason(local):
    scn, folder, rows = local
    built = _build(hop(dispersions=HOP_DISPERSIONS))
    p = built.params
    g = float(p.mu_m3ps2) / (float(p.terrain.reference_radius_m) + 20.0) ** 2
    first = mc.read_runs(folder / "runs.parquet")
    assert list(first["index"]) == list(range(RUNS))
    reasons = {r["end_reason"] for r in rows}
    assert {"touchdown", "crash", "DPS propellant out", "non-finite"} <= reasons, reasons
    tel_first = __import__("lemsim.sim.run", fromlist=["initial_telemetry"]).initial_telemetry(p, built.state)
    m0 = float(tel_first["true.mass_kg"])
    h0 = float(tel_first["true.altitude_m"])       # of the footpads: 20 m less the CG height
    rated = float(p.propulsion.dps_rated_thrust_n)
    for r in rows:
        huge = r["params.propulsion.dps_rated_thrust_n"] > 1e299
        dry = r["state.lem.dps_propellant_kg"] == 3.0
        if huge:
            assert r["end_reason"] == "non-finite", r
            continue
        thrust = r["params.sequencer.throttle[0]"] * rated
        if dry:      # 3 kg at F/c per second: out after 3 c / F seconds (plus the throttle lag)
            assert r["end_reason"] == "DPS propellant out", r
            t_out = 3.0 * float(p.propulsion.dps_exhaust_velocity_mps) / thrust + float(p.propulsion.dps_lag_s)
            assert abs(r["end_time_s"] - t_out) <= 0.15, (r["end_time_s"], t_out)
            continue
        fall = _vertical_fall(h0, -1.0, thrust, float(p.propulsion.dps_lag_s), m0,
                              float(p.propulsion.dps_exhaust_velocity_mps), g, scn.run.duration_s)
        if fall is None:        # still hovering or climbing at the end time
            assert r["end_reason"] == "end time" and r["end_time_s"] == scn.run.duration_s, r
            continue
        t_c, v_c = fall
        print(r["index"], r["touchdown_time_s"], t_c, r["touchdown_vertical_speed_mps"], v_c)
        # (the 1-D model leaves out the local vertical turning under the drift and the Moon's rotation)
        assert r["touchdown_time_s"] == pytest.approx(t_c, rel=0.005, abs=0.03), (r["index"], t_c)
        assert r["touchdown_vertical_speed_mps"] == pytest.approx(v_c, abs=0.03), (r["index"], v_c)
        if abs(v_c - 10.0 * FT) > 0.1:
            assert r["end_reason"] == ("crash" if v_c > 10.0 * FT else "touchdown"), (r, v_c)
    # the reduced-rate telemetry: every 5th record of each run, t = 0 first
    tel = __import__("lemsim.sim.recorder", fromlist=["read"]).read(folder / "telemetry" / "run_000000.parquet")
    assert np.allclose(np.diff(tel["time_s"]), 0.5) and tel["time_s"][0] == 0.0
    assert (folder / "report.html").is_file() and (folder / "footprint.png").is_file()


def test_rerun_flies_one_run_alone_equal_to_its_row(local, tmp_path):
    scn, folder, rows = local
    recorded = mc.read_runs(folder / "runs.parquet")
    # one run of each end reason, each flown alone (not vmapped) by lemsim rerun: the vmapped
    # members, the non-finite one among them, equal the runs one by one
    picks = {}
    for r in rows:
        picks.setdefault(r["end_reason"], r["index"])
    for why, i in picks.items():
        result, row = mc.rerun(folder, i, out_dir=tmp_path, write_report=False)
        rec = {k: v[i] for k, v in recorded.items()}
        assert mc.rows_equal(row, rec), (why, i, mc.row_differences(row, rec))
        assert (tmp_path / f"hop-run{i}" / "telemetry.parquet").is_file()
        assert result.summary["end_reason"] == rows[i]["end_reason"] or why == "crash"


def test_dask_batches_of_another_size_give_the_local_rows_and_a_killed_worker_loses_no_run(local, tmp_path):
    distributed = pytest.importorskip("distributed")
    scn, folder, rows = local
    text = (folder / "scenario.toml").read_text()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        pids = client.run(os.getpid)
        killed = []

        def progress(reasons):
            if not killed:              # the first batch is back: kill a worker in the middle of its next
                victim = sorted(pids.values())[0]
                os.kill(victim, signal.SIGKILL)
                killed.append(victim)

        got = mc.run_all(text, RUNS, 2, client=client, progress=progress)
    assert killed
    assert [r["index"] for r in got] == list(range(RUNS))
    # batches of 2 on the workers, of 5 here: the same rows to the bit
    for a, b in zip(rows, got):
        assert mc.rows_equal(a, b), (a["index"], mc.row_differences(a, b))
    # and the same runs.parquet, byte for byte
    path = mc.write_runs(got, tmp_path / "runs.parquet")
    assert path.read_bytes() == (folder / "runs.parquet").read_bytes()


def test_the_commands_run_a_monte_carlo_and_rerun_a_run(local, tmp_path):
    from typer.testing import CliRunner

    from lemsim.cli import app
    from lemsim.sim.provenance import scenario_toml

    scn, folder, rows = local
    path = tmp_path / "hop.toml"
    path.write_text(scenario_toml(scn))
    runner = CliRunner()
    res = runner.invoke(app, ["montecarlo", str(path), "--runs", "4", "--batch", "2", "--out", str(tmp_path),
                              "--no-report"])
    assert res.exit_code == 0, res.output
    assert "success rate" in res.output and "95 % CI" in res.output
    got = mc.read_runs(tmp_path / "hop" / "montecarlo" / "runs.parquet")
    for i in range(4):
        assert mc.rows_equal(rows[i], {k: v[i] for k, v in got.items()}), i
    res = runner.invoke(app, ["rerun", str(tmp_path / "hop" / "montecarlo"), "1", "--no-report"])
    assert res.exit_code == 0 and "equal to its row in runs.parquet" in res.output, res.output
    # fewer runs than the default batch: one batch of that many, and montecarlo.json says so
    res = runner.invoke(app, ["montecarlo", str(path), "--runs", "2", "--out", str(tmp_path / "two"), "--no-report"])
    assert res.exit_code == 0, res.output
    meta = json.loads((tmp_path / "two" / "hop" / "montecarlo" / "montecarlo.json").read_text())
    assert meta["runs"] == 2 and meta["batch"] == 2, meta
    bad = runner.invoke(app, ["rerun", str(tmp_path / "hop" / "montecarlo"), "7"])
    assert bad.exit_code == 2 and "not in" in bad.output
    data = hop(dispersions={"params": {"propulsion.dps_isp_s": {"dist": "normal", "sigma": 1.0}}})
    from lemsim.sim.provenance import to_toml

    (tmp_path / "bad.toml").write_text(to_toml(data))
    bad = runner.invoke(app, ["montecarlo", str(tmp_path / "bad.toml"), "--runs", "2"])
    assert bad.exit_code == 2 and "dispersions.params.propulsion.dps_isp_s" in bad.output
