"""Linear covariance against a linear toy case with a closed form: an unpowered drop whose
touchdown point is linear in the dispersed initial horizontal position and velocity (uniform,
normal and truncated normal). The Monte Carlo sample mean and covariance match the closed form
within sampling error; the linear-covariance prediction matches it to a tight tolerance."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

sys.path.insert(0, str(Path(__file__).parent))

from mc_scenarios import EPOCH, drop  # noqa: E402

from lemsim.analysis import lincov  # noqa: E402
from lemsim.analysis import montecarlo as mc  # noqa: E402
from lemsim.sim import dispersions as disp  # noqa: E402
from lemsim.sim import scenario  # noqa: E402
from lemsim.time import Epoch  # noqa: E402
from lemsim.world import moon  # noqa: E402

HEIGHT, SINK, DRIFT = 5.0, 0.5, (0.3, -0.2)     # 2 m of footpad height: a 1.3 s fall, 2.6 m/s at contact
W_POS, S_VY = 2.0, 0.4                          # uniform ± 2 m on y; normal σ 0.4 m/s on v_y
S_VZ, LO_VZ, HI_VZ = 0.5, -0.25, 1.0            # truncated normal on v_z: σ 0.5 within [−0.5σ, +2σ] of nominal
DISPERSIONS = {"seed": 3, "state": {
    "lem.position_m[1]": {"dist": "uniform", "half_width": W_POS},
    "lem.velocity_mps[1]": {"dist": "normal", "sigma": S_VY},
    "lem.velocity_mps[2]": {"dist": "truncated_normal", "sigma": S_VZ, "low": None, "high": None},
}}
N = 400


def _dispersions(built_nominal):
    v = np.asarray(built_nominal.state.lem.velocity_mps)
    d = json.loads(json.dumps(DISPERSIONS))
    d["state"]["lem.velocity_mps[2]"].update(low=float(v[2] + LO_VZ), high=float(v[2] + HI_VZ))
    return d


def _closed_form(p, h_foot):
    """(mean, covariance) of (east m, north m, touchdown time s) from the free fall: fall time
    t_f = (−s + √(s² + 2 g h))/g with g = μ/r²; touchdown displaced by δy + u_y t_f along the
    M-frame y axis and u_z t_f along z (the ground-relative drift u), mapped to east/north at
    the start's sub-point through the selenographic frame at the epoch (the Moon turns by
    1e-5 rad in the fall; Coriolis moves the point by 0.2 mm: both neglected)."""
    g = float(p.mu_m3ps2) / (moon.RADIUS_M + HEIGHT) ** 2
    t_f = (-SINK + math.sqrt(SINK ** 2 + 2.0 * g * h_foot)) / g
    s0 = np.asarray(moon.moon_rotation(Epoch.from_utc_iso(EPOCH)).s_from_m0)
    up = s0[:, 0]
    lat, lon = math.asin(up[2]), math.atan2(up[1], up[0])
    east = np.array([-math.sin(lon), math.cos(lon), 0.0])
    north = np.array([-math.sin(lat) * math.cos(lon), -math.sin(lat) * math.sin(lon), math.cos(lat)])
    a = np.stack([east, north]) @ s0[:, 1:3]              # M-frame (y, z) -> (east, north)
    tn = stats.truncnorm(LO_VZ / S_VZ, HI_VZ / S_VZ, loc=0.0, scale=S_VZ)
    mean_yz = np.array([DRIFT[0] * t_f, (DRIFT[1] + tn.mean()) * t_f])
    cov_yz = np.diag([W_POS ** 2 / 3.0 + (S_VY * t_f) ** 2, tn.var() * t_f ** 2])
    mean = np.r_[a @ mean_yz, t_f]
    cov = np.zeros((3, 3))
    cov[:2, :2] = a @ cov_yz @ a.T
    return mean, cov, (math.degrees(lat), math.degrees(lon)), tn


def _en(lat_deg, lon_deg, ref):
    """East and north (m) of points about ``ref`` on the reference sphere (small offsets)."""
    lat0, lon0 = math.radians(ref[0]), math.radians(ref[1])
    return (moon.RADIUS_M * math.cos(lat0) * (np.radians(lon_deg) - lon0), moon.RADIUS_M * (np.radians(lat_deg) - lat0))


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    from lemsim.sim.run import initial_telemetry

    nominal = scenario.build(scenario.parse(drop(HEIGHT, SINK, DRIFT)))
    data = drop(HEIGHT, SINK, DRIFT, dispersions=_dispersions(nominal))
    scn = scenario.parse(data)
    built = scenario.build(scn)
    h_foot = float(initial_telemetry(built.params, built.state)["true.altitude_m"])
    out = tmp_path_factory.mktemp("lincov")
    folder, rows = mc.montecarlo(scn, N, out, batch=N // 2)          # lincov: automatic (all Gaussian-like)
    return built, folder, rows, _closed_form(built.params, h_foot), data


def test_the_sampled_mean_and_covariance_match_the_closed_form(toy):
    built, folder, rows, (mean, cov, ref, _), _ = toy
    # every run touches down (a few beyond the gear's 4 ft/s horizontal limit: "crash")
    reasons = [r["end_reason"] for r in rows]
    assert set(reasons) <= {"touchdown", "crash"} and reasons.count("touchdown") > 0.9 * N, set(reasons)
    lat = np.array([r["touchdown_latitude_deg"] for r in rows])
    lon = np.array([r["touchdown_longitude_deg"] for r in rows])
    x = np.column_stack([*_en(lat, lon, ref), [r["touchdown_time_s"] for r in rows]])
    xbar, s = x.mean(axis=0), np.cov(x[:, :2].T)
    # the mean: each coordinate within 4 standard errors, and Hotelling's N (x̄−μ)ᵀ Σ⁻¹ (x̄−μ) below
    # the χ²(2) quantile at 1 − 1e-4
    se = np.sqrt(np.diag(cov[:2, :2]) / N)
    assert np.all(np.abs(xbar[:2] - mean[:2]) < 4.0 * se), (xbar, mean, se)
    d = xbar[:2] - mean[:2]
    assert N * d @ np.linalg.solve(cov[:2, :2], d) < stats.chi2.ppf(1 - 1e-4, 2)
    # the fall time does not depend on the horizontal dispersions
    assert np.all(np.abs(x[:, 2] - mean[2]) < 1e-3), (x[:, 2].min(), x[:, 2].max(), mean[2])
    # the covariance: (N−1) s_ii/σ_ii within the χ²(N−1) quantiles at 1e-4 and 1 − 1e-4, and the
    # likelihood-ratio statistic (N−1)[tr(Σ⁻¹S) − ln det(Σ⁻¹S) − p] below χ²(p(p+1)/2) at 1 − 1e-4
    # (Gaussian theory: the uniform and the truncated normal have lighter tails, so the bounds
    # are conservative for them)
    for i in range(2):
        q = (N - 1) * s[i, i] / cov[i, i]
        assert stats.chi2.ppf(1e-4, N - 1) < q < stats.chi2.ppf(1 - 1e-4, N - 1), (i, s[i, i], cov[i, i])
    m = np.linalg.solve(cov[:2, :2], s)
    lr = (N - 1) * (np.trace(m) - math.log(np.linalg.det(m)) - 2)
    assert lr < stats.chi2.ppf(1 - 1e-4, 3), (lr, s, cov)
    # the spread is not trivially small: the footprint is a metre or two across
    assert np.sqrt(np.diag(cov[:2, :2])).min() > 0.3


def test_the_linear_covariance_matches_the_closed_form(toy):
    built, folder, rows, (mean, cov, ref, tn), _ = toy
    d = json.loads((folder / "lincov.json").read_text())
    assert d["excluded"] == [] and d["end_reason_at_mean"] == "touchdown"
    sig = {v["name"]: v["sigma"] for v in d["variables"]}
    mu = {v["name"]: v["mean"] for v in d["variables"]}
    v0 = np.asarray(built.state.lem.velocity_mps)
    assert sig["state.lem.position_m[1]"] == pytest.approx(W_POS / math.sqrt(3.0), rel=1e-12)
    assert sig["state.lem.velocity_mps[1]"] == pytest.approx(S_VY, rel=1e-12)
    assert sig["state.lem.velocity_mps[2]"] == pytest.approx(tn.std(), rel=1e-9)
    assert mu["state.lem.velocity_mps[2]"] == pytest.approx(v0[2] + tn.mean(), abs=1e-9)
    names = d["figures"]
    i_lat, i_lon, i_t = names.index("touchdown_latitude_deg"), names.index("touchdown_longitude_deg"), \
        names.index("touchdown_time_s")
    c = np.asarray(d["covariance"])
    # the prediction in lat/lon mapped to east/north here (independently of lincov's own map)
    e, n = _en(d["mean"]["touchdown_latitude_deg"], d["mean"]["touchdown_longitude_deg"], ref)
    t = np.diag([moon.RADIUS_M * math.cos(math.radians(ref[0])), moon.RADIUS_M]) * math.pi / 180.0
    c_en = t @ c[np.ix_([i_lon, i_lat], [i_lon, i_lat])] @ t.T
    assert abs(e - mean[0]) < 1e-4 and abs(n - mean[1]) < 1e-4, (e, n, mean)          # 0.1 mm
    assert np.linalg.norm(c_en - cov[:2, :2]) < 1e-4 * np.linalg.norm(cov[:2, :2]), (c_en, cov)
    assert d["mean"]["touchdown_time_s"] == pytest.approx(mean[2], abs=1e-4)
    assert math.sqrt(c[i_t, i_t]) < 1e-4
    # the footprint block on the report's map (about the sample mean: no target site) agrees
    fp = d["footprint"]
    ref_mc = (float(np.mean([r["touchdown_latitude_deg"] for r in rows])),
              float(np.mean([r["touchdown_longitude_deg"] for r in rows])))
    assert (fp["reference_latitude_deg"], fp["reference_longitude_deg"]) == pytest.approx(ref_mc, abs=1e-12)
    assert np.linalg.norm(np.asarray(fp["covariance_en_m2"]) - cov[:2, :2]) < 1e-3 * np.linalg.norm(cov[:2, :2])
    w = np.linalg.eigvalsh(cov[:2, :2])
    assert fp["ellipse_3sigma_semi_major_m"] == pytest.approx(3.0 * math.sqrt(w[1]), rel=1e-3)
    # the report draws it and tabulates sample against linear
    page = (folder / "report.html").read_text()
    assert "Linear covariance" in page and "linear σ" in page and (folder / "footprint.png").is_file()
    meta = json.loads((folder / "montecarlo.json").read_text())
    assert meta["lincov"]["touchdown_time_s"]["mean"] == pytest.approx(mean[2], abs=1e-3)


def test_lemsim_sensitivity_with_the_dispersions_writes_the_same_prediction(toy, tmp_path):
    from typer.testing import CliRunner

    from lemsim.cli import app
    from lemsim.sim.provenance import to_toml

    built, folder, rows, _, data = toy
    path = tmp_path / "drop.toml"
    path.write_text(to_toml(data))
    runner = CliRunner()
    res = runner.invoke(app, ["sensitivity", str(path), "--dispersions", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "linear covariance: touchdown σ east" in res.output
    got = json.loads((tmp_path / "hop" / "sensitivity" / "lincov.json").read_text())
    want = json.loads((folder / "lincov.json").read_text())
    assert got["figures"] == want["figures"]
    assert np.allclose(got["covariance"], want["covariance"], rtol=1e-12, atol=0.0)
    sens = json.loads((tmp_path / "hop" / "sensitivity" / "sensitivity.json").read_text())
    assert sens["wrt"] == ["state.lem.position_m[1]", "state.lem.velocity_mps[1]", "state.lem.velocity_mps[2]"]
    bad = runner.invoke(app, ["sensitivity", str(path), "--dispersions", "--wrt", "mass.descent_dry_kg"])
    assert bad.exit_code == 2 and "one of them" in bad.output
    bad = runner.invoke(app, ["sensitivity", str(path)])
    assert bad.exit_code == 2 and "one of them" in bad.output


def test_lemsim_sensitivity_check_flies_each_dispersion_at_one_sigma(toy, tmp_path):
    """``--dispersions --check``: two runs per variable at its mean ± σ. The drop's touchdown
    point is linear in the dispersed position and velocity, so the runs' slopes are the
    derivative (nothing flagged, central slopes = Jacobian); its horizontal speed is the norm of
    the drift, convex, and ±σ of v_y (0.4 m/s against a 0.3 m/s drift along it) brings it near
    zero: flagged nonlinear, left slope < derivative < right slope. The refusals of --step."""
    from typer.testing import CliRunner

    from lemsim.cli import app
    from lemsim.sim.provenance import to_toml

    _, _, _, _, data = toy
    path = tmp_path / "drop.toml"
    path.write_text(to_toml(data))
    runner = CliRunner()
    res = runner.invoke(app, ["sensitivity", str(path), "--dispersions", "--check", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "derivatives flagged" in res.output, res.output
    c = json.loads((tmp_path / "hop" / "sensitivity" / "check.json").read_text())
    assert c["steps"] == pytest.approx([W_POS / math.sqrt(3.0), S_VY, c["steps"][2]], rel=1e-12)
    assert 0.0 < c["steps"][2] < S_VZ                 # the truncated normal's σ, narrower than its parent's
    for f in ("touchdown_latitude_deg", "touchdown_longitude_deg"):
        i = c["figures"].index(f)
        jac, central = np.array(c["jacobian"][i]), np.array(c["central"][i])
        assert np.all(np.abs(central - jac) <= 1e-6 * np.max(np.abs(jac))), (f, jac, central)
        assert c["flags"][i] == ["", "", ""]
    i = c["figures"].index("touchdown_horizontal_speed_mps")
    assert "nonlinear" in c["flags"][i][1] and c["left"][i][1] < c["jacobian"][i][1] < c["right"][i][1], c["flags"]
    assert "touchdown_horizontal_speed_mps / state.lem.velocity_mps[1]: nonlinear" in res.output
    for args, why in [(["--dispersions", "--check", "--step", "1"], "σ"), (["--wrt", "mass.descent_dry_kg", "--check"], "--step"),
                      (["--wrt", "mass.descent_dry_kg", "--step", "1"], "for --check"),
                      (["--wrt", "mass.descent_dry_kg,mass.ascent_dry_kg", "--check", "--step", "1,2,3"], "3 values"),
                      (["--wrt", "mass.descent_dry_kg", "--check", "--step", "-1"], "positive")]:
        bad = runner.invoke(app, ["sensitivity", str(path), *args, "--out", str(tmp_path / "refused")])
        assert bad.exit_code == 2 and why in bad.output, (args, bad.output)
        assert not (tmp_path / "refused").exists()
    text = runner.invoke(app, ["sensitivity", "--help"], env={"COLUMNS": "200"}).output
    assert "scenario's [dispersions]" in text and "'scatter'" in text, text      # rich keeps the brackets


# --- the moments and the refusals (no runs) ----------------------------------------------------


@pytest.mark.parametrize("low, high", [(-0.5, 2.0), (None, 1.0), (-1.0, None), (2.0, 4.0), (-6.0, -5.5)])
def test_truncated_normal_moments_match_scipy(low, high):
    c, s = 3.0, 2.0
    m, sd = lincov.truncated_normal_moments(c, s, None if low is None else c + s * low,
                                            None if high is None else c + s * high)
    ref = stats.truncnorm(-np.inf if low is None else low, np.inf if high is None else high, loc=c, scale=s)
    assert m == pytest.approx(ref.mean(), rel=1e-10) and sd == pytest.approx(ref.std(), rel=1e-8)


def _plan(d):
    return disp.plan(scenario.build(scenario.parse(drop(dispersions=d))))


def test_what_the_linear_model_leaves_out_is_listed_and_a_plan_without_variables_refused(tmp_path):
    d = {"params": {"propulsion.dps_lag_s": {"dist": "bernoulli", "probability": 0.1, "value": 0.5},
                    "imu.accel.bias_mps2": {"dist": "uniform", "half_width": [1e-4, 2e-4, 3e-4]},
                    "mass.dps_tank_yz_m": {"dist": "normal", "sigma": 0.01}},
         "malfunctions": {"rcs-jet-01-failed-off": 0.1}}
    vs, excluded = lincov.variables(_plan(d))
    assert [v.wrt for v in vs] == [f"imu.accel.bias_mps2[{k}]" for k in range(3)]
    assert [v.sigma for v in vs] == pytest.approx([w / math.sqrt(3.0) for w in (1e-4, 2e-4, 3e-4)])
    assert {x["name"] for x in excluded} == {"params.propulsion.dps_lag_s", "malfunction.rcs-jet-01-failed-off",
                                             "params.mass.dps_tank_yz_m"}
    assert not lincov.all_gaussian_like(_plan(d))
    ev = [{"at_s": 0.5, "set": {"propulsion.dps_lag_s": 0.3}}]
    d_ev = {"params": {"events.at_s[0]": {"dist": "uniform", "low": 0.2, "high": 0.8},
                       "propulsion.dps_lag_s": {"dist": "normal", "sigma": 0.01},
                       "propulsion.dps_min_throttle": {"dist": "normal", "sigma": 0.01}}}
    vs, excluded = lincov.variables(disp.plan(scenario.build(scenario.parse(drop(dispersions=d_ev) | {"events": ev}))))
    assert [v.wrt for v in vs] == ["propulsion.dps_min_throttle"]
    assert {x["name"] for x in excluded} == {"params.events.at_s[0]", "params.propulsion.dps_lag_s"}
    # an absolute uniform: the midpoint and (b − a)/√12
    vs, _ = lincov.variables(_plan({"params": {"mass.descent_dry_kg": {"dist": "uniform", "low": 1990.0,
                                                                        "high": 2050.0}}}))
    assert (vs[0].mean, vs[0].sigma) == pytest.approx((2020.0, 60.0 / math.sqrt(12.0)))
    # (a value dispersed twice is refused when the scenario is built: tests/test_montecarlo.py)
    only_switches = {"params": {"propulsion.dps_lag_s": {"dist": "bernoulli", "probability": 0.1, "value": 0.5}}}
    scn = scenario.parse(drop(dispersions=only_switches))
    with pytest.raises(scenario.ScenarioError, match="no normal, truncated normal or uniform"):
        mc.montecarlo(scn, 2, tmp_path, lincov=True)
    assert not (tmp_path / "hop").exists()                  # refused before any run
