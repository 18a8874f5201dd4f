"""Pre-launch computations of the ascent (sheet N, N-PL1 … N-PL11): lemsim.lgc.ascent_prelaunch.

Oracles written here in NumPy: the CSM plane's node and the argument of latitude from h = r × v,
the two-body Hohmann transfer (vis-viva) for the lead angle and ΔV_2, SciPy integration of the
two-body equations for the Kepler timing, the circular coplanar closed form U(t) = U_0 + (n − ω)t
for the lift-off time, and the universal-variable Lambert of tests/test_lambert.py (bisection,
independent of lgc/lambert.py) for a brute-force window scan whose edges are found by bisection.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from lemsim.lgc import ascent_prelaunch as ap
from lemsim.pytree import replace
from lemsim.world.moon import MoonRotation
from test_lambert import uv_lambert

MU, R = 4.902778e12, 1_738_090.0
FT, NMI, DEG = 0.3048, 1852.0, math.pi / 180.0
W_MOON = 2.6617e-6
WINDOW = jax.jit(ap.launch_window)              # one compile for the module's scans
R_BO, R_C = R + 60_000.0 * FT, R + 60.0 * NMI


def _moon():
    return MoonRotation(s_from_m0=jnp.eye(3), omega_s_radps=jnp.array([0.0, 0.0, W_MOON]))


def _circular(incl, u0, radius=R_C):
    """A circular CSM orbit with its node on +X, inclination ``incl``, at argument of latitude u0."""
    h = np.array([0.0, -math.sin(incl), math.cos(incl)])
    ex = np.array([1.0, 0.0, 0.0])
    ey = np.cross(h, ex)
    vc = math.sqrt(MU / radius)
    return (radius * (math.cos(u0) * ex + math.sin(u0) * ey), vc * (-math.sin(u0) * ex + math.cos(u0) * ey),
            ex, ey, h)


def _two_body(r0, v0, t):
    f = lambda _, x: np.concatenate([x[3:], -MU * x[:3] / np.linalg.norm(x[:3]) ** 3])  # noqa: E731
    return solve_ivp(f, (0.0, t), np.concatenate([r0, v0]), method="DOP853", rtol=1e-12, atol=1e-6).y[:, -1]


def test_csm_plane_axes_and_argument_of_latitude():
    """(N-PL2, N-PL3) for an inclined elliptic orbit: ĥ, the node k̂ × ĥ, ê_y = ĥ × N̂ and
    u = ∠(N̂, r) about ĥ, all computed here from h = r × v."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        r = rng.normal(size=3)
        r *= (R + 100e3) / np.linalg.norm(r)
        v = rng.normal(size=3)
        v -= (v @ r) / (r @ r) * r
        v *= 1.05 * math.sqrt(MU / np.linalg.norm(r)) / np.linalg.norm(v)
        orb = ap.csm_orbit(r, v, MU)
        h = np.cross(r, v)
        h /= np.linalg.norm(h)
        node = np.cross([0.0, 0.0, 1.0], h)
        node /= np.linalg.norm(node)
        assert np.allclose(orb.h_hat, h, atol=1e-14) and np.allclose(orb.e_x, node, atol=1e-12)
        assert np.allclose(orb.e_y, np.cross(h, node), atol=1e-12)
        u = math.atan2(np.cross(node, r) @ h, node @ r) % (2 * math.pi)
        assert float(ap.argument_of_latitude(orb, r)) == pytest.approx(u, abs=1e-12)
        assert math.cos(float(orb.elements.inclination_rad)) == pytest.approx(h[2], abs=1e-12)


def test_kepler_timing_lands_the_csm_on_the_target_argument_of_latitude():
    """(N-PL4) elliptic: the time from u1 to u2 flown with SciPy ends at u2; circular: Δu/n."""
    rp, ra = R + 15 * NMI, R + 65 * NMI
    a = 0.5 * (rp + ra)
    vp = math.sqrt(MU * (2 / rp - 1 / a))
    r0, v0 = np.array([rp, 0.0, 0.0]), np.array([0.0, vp * math.cos(0.3), vp * math.sin(0.3)])
    orb = ap.csm_orbit(r0, v0, MU)
    for u1, u2 in ((0.4, 2.9), (5.0, 1.0), (1.0, 1.0 + 2 * math.pi - 0.01)):
        st = ap.csm_on_conic(orb, u1, MU)
        dt = float(ap.csm_time_between(orb, u1, u2))
        x = _two_body(np.asarray(st[0]), np.asarray(st[1]), dt)
        assert float(ap.argument_of_latitude(orb, x[:3])) == pytest.approx(u2 % (2 * math.pi), abs=2e-9)
        assert dt > 0.0
    r0, v0, *_ = _circular(0.2, 0.0)
    orb = ap.csm_orbit(r0, v0, MU)
    n = math.sqrt(MU / R_C ** 3)
    assert float(ap.csm_time_between(orb, 0.5, 2.0)) == pytest.approx(1.5 / n, rel=1e-12)
    assert float(ap.csm_time_between(orb, 2.0, 0.5, 1.0)) == pytest.approx((2 * math.pi - 1.5 + 2 * math.pi) / n,
                                                                            rel=1e-12)


def test_hohmann_lead_angle_burnout_speed_and_delta_v2():
    """(N-PL3, N-PL6, N-PL11) coplanar circular, burnout at the site (θ_BO = 0, Δt_BO = 0): the
    transfer of θ_ff = 180° needs the Hohmann time, so the lead is U = π − n_C t_H; V_BO and ΔV_2
    are the vis-viva perilune speed and the circularisation at apolune (hand two-body; the
    derived figures of ../shared/seed/UNBUILT.md A.4: 6.73°, 3,434 s, 5,551.6 ft/s, 69.2 ft/s)."""
    a = 0.5 * (R_BO + R_C)
    t_h = math.pi * math.sqrt(a ** 3 / MU)
    n = math.sqrt(MU / R_C ** 3)
    u_h = math.pi - n * t_h
    v_bo = math.sqrt(MU * (2 / R_BO - 1 / a))
    dv2 = math.sqrt(MU / R_C) - math.sqrt(MU * (2 / R_C - 1 / a))
    assert (u_h / DEG, t_h, v_bo / FT, dv2 / FT) == pytest.approx((6.73, 3434.0, 5551.6, 69.2), abs=0.6)
    lam = 0.7
    r0, v0, *_ = _circular(0.0, 1.9)
    orb = ap.csm_orbit(r0, v0, MU)
    pp = replace(ap.PrelaunchParams.default(), powered_angle_rad=jnp.asarray(0.0), powered_time_s=jnp.asarray(0.0),
                 gravity_loss_mps=jnp.asarray(100.0), tff_max_s=jnp.asarray(4000.0))
    site = R * np.array([math.cos(lam), math.sin(lam), 0.0])
    g = ap.transfer_for(pp, orb, site, u_h, math.pi, R_BO, R, MU)
    assert float(g.tff_s) == pytest.approx(t_h, rel=1e-10)
    assert float(g.burnout_speed_mps) == pytest.approx(v_bo, abs=1e-6)
    assert float(g.delta_v2_mps) == pytest.approx(dv2, abs=1e-6)
    assert float(g.delta_v_mps) == pytest.approx(v_bo + 100.0 + dv2, abs=1e-6)
    # the lead angle of the CSM over the site, the burnout vector at the site
    assert float(ap.lead_angle(orb, R_C * np.array([math.cos(lam + u_h), math.sin(lam + u_h), 0.0]), site)) \
        == pytest.approx(u_h, abs=1e-12)
    assert np.allclose(np.asarray(g.burnout_m) / R_BO, site / R, atol=1e-12)


def test_burnout_vectors_of_both_steering_modes():
    """(N-PL6) 3-D: r̂_BO in the CSM plane, θ_BO past the site's projection; great circle:
    r̂_BO in the plane of r_LO and r_C/I, θ_BO from r_LO; θ_ff about the plane normal."""
    r0, v0, ex, ey, h = _circular(3.0 * DEG, 0.2)
    orb = ap.csm_orbit(r0, v0, MU)
    site = R * np.array([math.cos(0.01) * math.cos(0.4), math.cos(0.01) * math.sin(0.4), math.sin(0.01)])
    th = 10.5 * DEG
    rb, u_bo = ap.burnout_direction_3d(orb, site, th)
    rb = np.asarray(rb)
    assert abs(rb @ h) < 1e-15 and np.linalg.norm(rb) == pytest.approx(1.0, abs=1e-15)
    proj = site - (site @ h) * h
    ang = math.atan2(np.cross(proj, rb) @ h, proj @ rb)
    assert ang == pytest.approx(th, abs=1e-12)
    r_ci = np.asarray(ap.csm_on_conic(orb, float(u_bo) + 2.0, MU)[0])
    assert float(ap.free_flight_angle(rb, r_ci, h)) == pytest.approx(2.0, abs=1e-12)
    rg, hl = ap.burnout_direction_great_circle(site, r_ci, th)
    rg, hl = np.asarray(rg), np.asarray(hl)
    n = np.cross(site, r_ci)
    n /= np.linalg.norm(n)
    assert abs(rg @ n) < 1e-15 and np.allclose(hl, n, atol=1e-15)
    assert math.acos(np.clip(rg @ site / R, -1, 1)) == pytest.approx(th, abs=1e-9)
    assert float(ap.free_flight_angle(rg, r_ci, hl)) == pytest.approx(
        math.acos(site @ r_ci / (R * np.linalg.norm(r_ci))) - th, abs=1e-9)


# --- the window: brute force with the test's own Lambert ----------------------------------------------

INCL, U0 = 1.2 * DEG, 0.3
SITE_LAT, SITE_LON = 0.67408 * DEG, 23.47297 * DEG


def _window_case():
    r0, v0, ex, ey, h = _circular(INCL, U0)
    site_s = R * np.array([math.cos(SITE_LAT) * math.cos(SITE_LON), math.cos(SITE_LAT) * math.sin(SITE_LON),
                           math.sin(SITE_LAT)])
    pp = replace(ap.PrelaunchParams.default(), window_enabled=jnp.asarray(1.0), earliest_liftoff_s=jnp.asarray(0.0))
    return pp, r0, v0, ex, ey, h, site_s


def _np_delta_v(pp, ex, ey, site, lead, theta_ff):
    """ΔV of N-PL11 for rows of (U, θ_ff) in the CSM plane, with the NumPy universal-variable
    Lambert; inf where t_ff ∉ (0, t_ff,MAX], the transfer is not an ellipse or its arc dips below
    the surface."""
    lead, theta_ff = np.broadcast_arrays(np.asarray(lead, float), np.asarray(theta_ff, float))
    shape = lead.shape
    lead, theta_ff = lead.ravel(), theta_ff.ravel()
    n = math.sqrt(MU / R_C ** 3)
    u_site = math.atan2(site @ ey, site @ ex)
    u_bo = u_site + float(pp.powered_angle_rad)
    u_i = u_bo + theta_ff
    tff = np.mod(u_i - (u_site + lead), 2 * math.pi) / n - float(pp.powered_time_s)
    r1 = R_BO * (math.cos(u_bo) * ex + math.sin(u_bo) * ey) + 0.0 * theta_ff[:, None]
    r2 = R_C * (np.cos(u_i)[:, None] * ex + np.sin(u_i)[:, None] * ey)
    vc = math.sqrt(MU / R_C) * (-np.sin(u_i)[:, None] * ex + np.cos(u_i)[:, None] * ey)
    ok = (tff > 0) & (tff <= float(pp.tff_max_s))
    v1, v2, a = uv_lambert(r1, r2, np.where(ok, tff, 1000.0), MU, theta_ff)
    # flyable: an ellipse whose arc from burnout to intercept stays above the surface (N-LAM7)
    hv = np.cross(r1, v1)
    ev = np.cross(v1, hv) / MU - r1 / np.linalg.norm(r1, axis=-1)[:, None]
    hn = hv / np.linalg.norm(hv, axis=-1)[:, None]
    nu1 = np.mod(np.arctan2(np.sum(np.cross(ev, r1) * hn, -1), np.sum(ev * r1, -1)), 2 * math.pi)
    low = (a * (1 - np.linalg.norm(ev, axis=-1)) <= R) & (nu1 + theta_ff >= 2 * math.pi)
    ok = ok & (a > 0) & ~low
    dv = np.linalg.norm(v1, axis=-1) + float(pp.gravity_loss_mps) + np.linalg.norm(vc - v2, axis=-1)
    return np.where(ok, dv, np.inf).reshape(shape)


@pytest.fixture(scope="module")
def window():
    pp, r0, v0, ex, ey, h, site_s = _window_case()
    orb = ap.csm_orbit(r0, v0, MU)
    site = np.asarray(ap.site_position_m(site_s, _moon(), 0.0))
    win = WINDOW(pp, orb, site, R_BO, R, MU)
    return pp, ex, ey, site, win


def test_window_scan_equals_a_numpy_brute_force(window):
    """(N-PL7) every ΔV of the grid equals the NumPy universal-variable Lambert's (the same
    definitions: CSM timing, burnout vector, ΔV = V_BO + f + ΔV_2), the flyable mask included."""
    pp, ex, ey, site, win = window
    dv = _np_delta_v(pp, ex, ey, site, np.asarray(win.lead_rad)[:, None], np.asarray(win.theta_ff_rad)[None, :])
    got = np.asarray(win.delta_v_mps)
    assert np.array_equal(np.isfinite(got), np.isfinite(dv))
    f = np.isfinite(dv)
    assert f.sum() > 200
    assert np.max(np.abs(got[f] - dv[f])) < 1e-5
    assert float(win.ok) == 1.0


def test_window_edges_against_bisection_of_the_brute_force_margin(window):
    """(N-PL7) the edges U_min, U_max (margin interpolated between grid rows) against a bisection of
    the NumPy margin ΔV_MAX − min_θff ΔV(U, θ_ff) on the same θ_ff columns; inside the window every
    row has an admissible transfer, outside none."""
    pp, ex, ey, site, win = window
    th = np.asarray(win.theta_ff_rad)
    dvmax = float(pp.delta_v_max_mps)
    margin = lambda u: dvmax - np.min(_np_delta_v(pp, ex, ey, site, u, th))  # noqa: E731
    lead = np.asarray(win.lead_rad)
    inside = np.array([margin(u) >= 0 for u in lead])
    assert inside.any() and not inside[0] and not inside[-1]
    idx = np.nonzero(inside)[0]
    assert np.all(inside[idx[0]:idx[-1] + 1])                  # one connected window
    for lo, hi, got in ((lead[idx[0] - 1], lead[idx[0]], float(win.lead_min_rad)),
                        (lead[idx[-1] + 1], lead[idx[-1]], float(win.lead_max_rad))):
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if margin(mid) >= 0:
                hi = mid
            else:
                lo = mid
        assert got == pytest.approx(0.5 * (lo + hi), abs=0.05 * DEG), (got / DEG, lo / DEG)


@pytest.fixture(scope="module")
def planned():
    pp, r0, v0, ex, ey, h, site_s = _window_case()
    res = jax.jit(ap.prelaunch)(pp, r0, v0, 0.0, site_s, _moon(), R_BO, R, MU)
    return pp, r0, v0, ex, ey, h, site_s, res


def test_liftoff_at_the_window_centre_and_the_window_in_time(planned):
    """(N-PL8) U(t_LO) (the CSM and the rotating site, computed here) is the window's centre, the
    lead angle grows at n_C − ω_M cos i, and the window opens and closes half its width either
    side; T_I = t_LO + Δt_BO + t_ff with the CSM there the SciPy-flown CSM."""
    pp, r0, v0, ex, ey, h, site_s, res = planned
    assert float(res.ok) == 1.0
    t = float(res.liftoff_time_s)
    n = math.sqrt(MU / R_C ** 3)
    rate = n - W_MOON * math.cos(INCL)
    assert float(res.lead_rate_radps) == pytest.approx(rate, rel=1e-12)
    x = _two_body(r0, v0, t)
    a = W_MOON * t
    site = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]]) @ site_s
    u = lambda r: math.atan2(r @ ey, r @ ex)  # noqa: E731
    lead = (u(x[:3]) - u(site) + math.pi) % (2 * math.pi) - math.pi
    centre = 0.5 * (float(res.lead_min_rad) + float(res.lead_max_rad))
    assert lead == pytest.approx(centre, abs=1e-7)
    assert float(res.lead_angle_rad) == pytest.approx(lead, abs=1e-7)
    half = 0.5 * (float(res.lead_max_rad) - float(res.lead_min_rad)) / rate
    assert float(res.window_open_s) == pytest.approx(t - half, abs=1e-6)
    assert float(res.window_close_s) == pytest.approx(t + half, abs=1e-6)
    assert 0.0 <= t <= 2 * math.pi / rate                       # the next window after t = 0
    t_i = float(res.intercept_time_s)
    assert t_i == pytest.approx(t + float(pp.powered_time_s) + float(res.tff_s), abs=1e-9)
    assert np.linalg.norm(_two_body(r0, v0, t_i)[:3] - np.asarray(res.csm_at_intercept_m)) < 1.0
    assert float(res.delta_v_mps) <= float(pp.delta_v_max_mps) and float(res.tff_s) <= float(pp.tff_max_s)


def test_chosen_transfer_is_the_least_delta_v_column_at_the_centre(planned):
    """The free-flight angle of the plan is the admissible column of least ΔV at the centre's lead
    angle (NumPy Lambert), and its ΔV_2 is |v_C/I − v_L/I| of that transfer."""
    pp, r0, v0, ex, ey, h, site_s, res = planned
    a = W_MOON * float(res.liftoff_time_s)
    site = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]]) @ site_s
    th = np.linspace(float(pp.theta_ff_min_rad), float(pp.theta_ff_max_rad), ap.FREE_FLIGHT_GRID)
    dv = _np_delta_v(pp, ex, ey, site, float(res.lead_angle_rad), th)
    j = int(np.argmin(dv))
    assert float(res.theta_ff_rad) == pytest.approx(th[j], abs=1e-12)
    assert float(res.delta_v_mps) == pytest.approx(dv[j], abs=1e-5)


def test_ascent_refsmmat_axes(planned):
    """(N-PL10) orthonormal, right-handed; X along the site's vertical at the planned lift-off,
    Z horizontal in the CSM plane along the CSM's motion, Y = Z × X."""
    pp, r0, v0, ex, ey, h, site_s, res = planned
    c = np.asarray(res.refsmmat)
    assert np.allclose(c @ c.T, np.eye(3), atol=1e-14) and np.linalg.det(c) == pytest.approx(1.0, abs=1e-14)
    a = W_MOON * float(res.liftoff_time_s)
    site = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]]) @ site_s
    assert np.allclose(c[0], site / np.linalg.norm(site), atol=1e-12)
    assert abs(c[2] @ h) < 1e-14 and abs(c[2] @ c[0]) < 1e-14
    assert c[2] @ np.cross(h, site) > 0.0                       # downrange: the CSM's direction of motion
    assert np.allclose(c[1], np.cross(c[2], c[0]), atol=1e-14)


def test_window_closed_when_delta_v_max_is_too_small():
    """No admissible transfer below the Hohmann ΔV: the window is flagged, the plan not ok."""
    pp, r0, v0, ex, ey, h, site_s = _window_case()
    pp = replace(pp, delta_v_max_mps=jnp.asarray(1_500.0))
    orb = ap.csm_orbit(r0, v0, MU)
    win = WINDOW(pp, orb, np.asarray(ap.site_position_m(site_s, _moon(), 0.0)), R_BO, R, MU)
    assert float(win.ok) == 0.0 and np.all(np.asarray(win.margin_mps) < 0.0)


def test_surface_alignment_brings_the_platform_to_the_ascent_refsmmat(tmp_path):
    """(N-PL10 and the AOT surface procedure) the `align-surface` run with the LGC in program 2
    and the platform's desired orientation the LGC's ascent REFSMMAT: the crew's two-star coarse
    and fine align leave the true platform within the seed's 100" fine-align tolerance of it, and
    that REFSMMAT is the one of the pre-launch (X through the site at the planned lift-off, which
    lies in the window after the alignment)."""
    import tomllib
    from importlib import resources

    from lemsim.api import run_scenario
    from lemsim.sim.provenance import to_toml

    data = tomllib.loads((resources.files("lemsim") / "scenarios" / "align-surface.toml").read_text())
    data["imu"]["refsmmat"] = "ascent"
    data["csm"] = {"site_pass": {"altitude_nmi": 60.0, "azimuth_deg": -90.0, "time_over_site_s": 2_200.0}}
    data["lgc"] = {"enabled": True, "program": "ascent", "ascent_ignition_time_s": 1_900.0,
                   "ascent_mode": "intercept", "ascent_launch_window": True, "landing_radar": False}
    data["world"] = dict(data.get("world", {}), gravity="spherical")    # program 3 with the CSM's conic
    f = tmp_path / "align-ascent.toml"
    f.write_text(to_toml(data))
    res = run_scenario(f, out_dir=tmp_path / "runs", write_report=False)
    s = res.summary
    assert s["alignment_converged"] and s["misalignment_after_arcsec"] <= 100.0
    assert s["misalignment_before_arcsec"] > 10_000.0                     # from degrees off
    pre = res.built.state.lgc.ascent.prelaunch
    assert float(pre.ok) == 1.0 and float(pre.liftoff_time_s) >= 1_900.0
    c = np.asarray(res.built.state.refsmmat)
    assert np.allclose(c, np.asarray(pre.refsmmat), atol=1e-15)           # the platform's target
    # the true platform against the REFSMMAT at the end (the IMU's own record of its error)
    tel = res.telemetry
    last = math.sqrt(sum(float(tel[f"imu.misalignment_{a}_arcsec"][-1]) ** 2 for a in "xyz"))
    assert last <= 100.0 and last == pytest.approx(s["misalignment_after_arcsec"], rel=1e-6)
    lp = res.built.params.lgc
    site = np.asarray(ap.site_position_m(lp.site_s, lp.moon, float(pre.liftoff_time_s)))
    assert np.allclose(c[0], site / np.linalg.norm(site), atol=1e-12)
