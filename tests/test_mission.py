"""The whole LEM mission in one run (sim/mission.py, lgc/surface.py) and the CSM's attitude hold
(vehicle/csm.py CSM-1 … CSM-3).

* the time skip keeps the landed state exact (checked on the mission's own run, no second
  compile): the LEM's Moon-fixed position unchanged to a millimetre, the CSM where an independent
  numpy Kepler propagation puts it, the LGC's surface state vector carried, the platform on the
  ascent REFSMMAT;
* the CSM's inertial hold is constant, its local-horizontal hold keeps the body axis on the local
  vertical over an orbit (closed form of the circular orbit), and the body-fixed points move
  with it (finite differences);
* ``mission`` lands, lifts off in its window and ends in station-keeping (one closed loop).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lemsim import frames
from lemsim.sim import scenario
from lemsim.sim.run import RunConfig, run
from lemsim.units import NMI
from lemsim.vehicle.csm import (ATTITUDE_LOCAL_HORIZONTAL, CsmAttitude, csm_body_from_m, csm_point, csm_rate_m)
from lemsim.world.moon import MU_M3PS2, RADIUS_M


def _kepler_np(r0, v0, dt, mu):
    """Two-body propagation by the classical elements and Newton on Kepler's equation (elliptic)."""
    r0, v0 = np.asarray(r0, float), np.asarray(v0, float)
    rn = np.linalg.norm(r0)
    a = 1.0 / (2.0 / rn - v0 @ v0 / mu)
    h = np.cross(r0, v0)
    e_vec = np.cross(v0, h) / mu - r0 / rn
    e = np.linalg.norm(e_vec)
    p_hat = e_vec / e if e > 1e-12 else r0 / rn
    q_hat = np.cross(h / np.linalg.norm(h), p_hat)
    nu0 = math.atan2(r0 @ q_hat, r0 @ p_hat)
    e0 = 2.0 * math.atan2(math.sqrt(1 - e) * math.sin(nu0 / 2), math.sqrt(1 + e) * math.cos(nu0 / 2))
    n = math.sqrt(mu / a ** 3)
    m = e0 - e * math.sin(e0) + n * dt
    ea = m
    for _ in range(30):
        ea -= (ea - e * math.sin(ea) - m) / (1 - e * math.cos(ea))
    b = a * math.sqrt(1 - e * e)
    x, y = a * (math.cos(ea) - e), b * math.sin(ea)
    edot = n / (1 - e * math.cos(ea))
    return x * p_hat + y * q_hat, -a * math.sin(ea) * edot * p_hat + b * math.cos(ea) * edot * q_hat


# --- a landed scenario for the section checks (validation, sheet J's CSM model) --------------------

SKIP_SCENARIO = {
    "name": "skip-test", "epoch_utc": "1969-07-21T17:53:50.8",
    "run": {"duration_s": 4.0, "base_rate_hz": 20.0, "record_rate_hz": 1.0, "chunk_records": 4,
            "stop_on_touchdown": False},
    "vehicle": {"dps_propellant_kg": 350.0},
    "initial": {"landed": {"latitude_deg": 0.67408, "longitude_deg": 23.47297, "heading_deg": 270.0}},
    "world": {"gravity": "spherical"},
    "csm": {"site_pass": {"altitude_nmi": 60.0, "azimuth_deg": -90.0, "time_over_site_s": 186.0}},
    "lgc": {"enabled": True, "program": "ascent", "ascent_ignition_time_s": 20_000.0, "ascent_mode": "intercept",
            "ascent_launch_window": True, "landing_radar": False, "rendezvous_program": False},
    "mission": {"lead_s": 30.0, "realign_misalignment_arcsec": [20.0, -10.0, 15.0]},
}


@pytest.fixture(scope="module")
def mission_flown():
    b = scenario.build(scenario.load("mission"))
    s, reason, tel = run(b.params, b.state, b.config)
    return b, s, reason, {k: np.asarray(v) for k, v in tel.items()}


def test_time_skip_keeps_the_landed_state_and_the_csm_exact(mission_flown):
    b, s, _, tel = mission_flown
    t = tel["time_s"]
    t_lo = float(s.lgc.ascent.planned_liftoff_s)
    # SKIP-1: one jump, to between lead_s and lead_s + one LGC cycle before the planned lift-off
    jump = float(s.mission.skip_s)
    k = int(np.argmax(np.diff(t) > 10.0))                  # record k before the skip, k + 1 after
    assert np.sum(np.diff(t) > 10.0) == 1 and abs((t[k + 1] - t[k]) - (jump + 2.0)) < 1e-6
    assert jump % 2.0 == 0.0 and 60.0 <= t_lo - (float(s.mission.skip_start_s) + jump) < 62.0
    assert t[k] <= float(s.mission.skip_start_s) < t[k + 1] - jump
    rot = b.params.moon

    def moon_fixed(r, at):
        # the Moon's rotation ω (S axes) from the epoch: a frame rotation by |ω| t about ω̂
        w = np.asarray(rot.omega_s_radps)
        nh, ang = w / np.linalg.norm(w), np.linalg.norm(w) * at
        sk = np.array([[0, -nh[2], nh[1]], [nh[2], 0, -nh[0]], [-nh[1], nh[0], 0]])
        a_sm = (math.cos(ang) * np.eye(3) + (1 - math.cos(ang)) * np.outer(nh, nh) - math.sin(ang) * sk) \
            @ np.asarray(rot.s_from_m0)
        return a_sm @ r

    def vec(name, unit, i):
        return np.array([tel[f"{name}_{a}_{unit}"][i] for a in "xyz"])

    # SKIP-2: the landed LEM at rest in the Moon-fixed frame across 21.6 h of clock (to a millimetre)
    p0, p1 = (moon_fixed(vec("true.position", "m", i), t[i]) for i in (k, k + 1))
    assert np.linalg.norm(p1 - p0) < 1e-3
    # SKIP-3: the CSM where an independent Kepler propagation over the skip puts it
    rk, vk = _kepler_np(vec("csm.position", "m", k), vec("csm.velocity", "mps", k), t[k + 1] - t[k],
                        float(b.params.mu_m3ps2))
    assert np.linalg.norm(rk - vec("csm.position", "m", k + 1)) < 0.01
    assert np.linalg.norm(vk - vec("csm.velocity", "mps", k + 1)) < 1e-5
    # SFC-2, SKIP-5: the LGC's surface state vector (its position put on its site radius at the
    # landing confirmation, the cycle before the skip) carried on its Moon model (the truth's
    # here): a record's LGC position is its cycle's, 2 s before the record; record k is the cycle
    # before the confirmation, still navigated with the descent's velocity error (≈ 0.1 m/s for
    # 2 s), against 357 km that the Moon turns the site over the skip
    l0, l1 = (moon_fixed(vec("lgc.position", "m", i), t[i] - 2.0) for i in (k, k + 1))
    r_site = float(b.params.lgc.nav.site_radius_m)
    assert np.linalg.norm(l1 / np.linalg.norm(l1) - l0 / np.linalg.norm(l0)) * r_site < 0.3
    assert abs(np.linalg.norm(l1) - r_site) < 0.05
    # SKIP-4: the platform realigned on the ascent REFSMMAT; the landing's REFSMMAT kept
    assert np.allclose(np.asarray(s.refsmmat), np.asarray(s.lgc.ascent.prelaunch.refsmmat), atol=1e-12)
    assert np.allclose(np.asarray(s.mission.landing_refsmmat), np.asarray(b.state.refsmmat), atol=0.0)
    # the guidance site's channels (in the landing REFSMMAT's axes) hold across the skip, where the
    # ascent's REFSMMAT in force would turn them by the Moon's 13° over it
    for ch in ("lgc.site_latitude_deg", "lgc.site_longitude_deg"):
        assert abs(tel[ch][k + 1] - tel[ch][k]) < 1e-6, (ch, tel[ch][k], tel[ch][k + 1])


# --- CSM attitude --------------------------------------------------------------------------------

def _circular_state(inc=0.4):
    rn = RADIUS_M + 60 * NMI
    vc = math.sqrt(MU_M3PS2 / rn)
    return rn, vc, np.array([rn, 0.0, 0.0]), np.array([0.0, vc * math.cos(inc), vc * math.sin(inc)])


def test_csm_inertial_hold_is_constant_and_local_horizontal_hold_tracks_the_vertical():
    from lemsim.vehicle.csm import csm_from_state, csm_state_at
    rn, vc, r0, v0 = _circular_state()
    n = vc / rn
    st = csm_from_state(r0, v0)
    body_from_lvlh = np.asarray(frames.body_dcm(math.pi, 0.0, 0.0))    # pitch 180°: nose to the Moon
    held = np.asarray(frames.body_dcm(0.3, -0.2, 1.1))
    inertial = CsmAttitude(mode=jnp.zeros(()), body_from_ref=jnp.asarray(held), transponder_body_m=jnp.zeros(3),
                           docking_target_body_m=jnp.zeros(3))
    lh = CsmAttitude(mode=jnp.asarray(ATTITUDE_LOCAL_HORIZONTAL), body_from_ref=jnp.asarray(body_from_lvlh),
                     transponder_body_m=jnp.zeros(3), docking_target_body_m=jnp.zeros(3))
    att_at = jax.jit(lambda a, t: (lambda rv: (csm_body_from_m(a, *rv), csm_rate_m(a, *rv)))(
        csm_state_at(st, t)))
    h_hat = np.cross(r0, v0) / np.linalg.norm(np.cross(r0, v0))
    period = 2 * math.pi / n
    for t in np.linspace(0.0, period, 13):
        c_in, w_in = (np.asarray(x) for x in att_at(inertial, t))
        assert np.array_equal(c_in, held) and np.all(w_in == 0.0)
        c_lh, w_lh = (np.asarray(x) for x in att_at(lh, t))
        up = math.cos(n * t) * r0 / rn + math.sin(n * t) * v0 / vc          # circular orbit, closed form
        assert np.dot(c_lh[0], -up) > 1.0 - 1e-12                            # body X on the local vertical, down
        along = math.cos(n * t) * v0 / vc - math.sin(n * t) * r0 / rn
        assert np.allclose(c_lh[2], -along, atol=1e-9)                     # pitch 180°: body Z aft
        assert np.allclose(w_lh, n * h_hat, rtol=1e-9)                       # the orbital rate


def test_body_fixed_point_moves_with_the_held_attitude():
    from lemsim.vehicle.csm import csm_from_state, csm_state_at
    _, _, r0, v0 = _circular_state()
    st = csm_from_state(r0, v0)
    d = jnp.asarray([4.0, 0.0, 1.9])
    lh = CsmAttitude(mode=jnp.asarray(ATTITUDE_LOCAL_HORIZONTAL), body_from_ref=jnp.asarray(
        frames.body_dcm(math.pi, 0.0, 0.0)), transponder_body_m=d, docking_target_body_m=jnp.zeros(3))
    pt = jax.jit(lambda t: csm_point(lh, *csm_state_at(st, t), d))
    r1, v1 = (np.asarray(x) for x in pt(100.0))
    rc, _ = (np.asarray(x) for x in csm_state_at(st, 100.0))
    assert abs(np.linalg.norm(r1 - rc) - float(jnp.linalg.norm(d))) < 1e-9
    h = 1e-2
    fd = (np.asarray(pt(100.0 + h)[0]) - np.asarray(pt(100.0 - h)[0])) / (2 * h)
    assert np.allclose(v1, fd, atol=1e-6)


def test_csm_attitude_section_is_validated():
    bad = dict(SKIP_SCENARIO, csm=dict(SKIP_SCENARIO["csm"], attitude={"mode": "tumbling"}))
    with pytest.raises(scenario.ScenarioError, match="csm.attitude.mode"):
        scenario.parse(bad)
    far = dict(SKIP_SCENARIO, csm=dict(SKIP_SCENARIO["csm"], attitude={"transponder_offset_m": [30.0, 0.0, 0.0]}))
    with pytest.raises(scenario.ScenarioError, match="20 m"):
        scenario.parse(far)


# --- the mission closed loop -------------------------------------------------------------------

def _quat_to_dcm_np(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)],
                     [2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)],
                     [2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)]])


def test_mission_lands_lifts_off_and_ends_station_keeping(mission_flown):
    from lemsim.analysis.summary import summarize
    b, s, reason, tel = mission_flown
    t = tel["time_s"]
    td = s.touchdown
    # landed, within the descent tests' bounds (great-circle miss from the targeted site)
    site = b.scenario.initial.descent_orbit
    pos = np.asarray(td.position_s_m)
    lat, lon = math.asin(pos[2] / np.linalg.norm(pos)), math.atan2(pos[1], pos[0])
    lat0, lon0 = math.radians(site.site_latitude_deg), math.radians(site.site_longitude_deg)
    c = math.sin(lat) * math.sin(lat0) + math.cos(lat) * math.cos(lat0) * math.cos(lon - lon0)
    miss = math.acos(min(1.0, c)) * RADIUS_M
    assert miss <= 200.0
    assert float(td.vertical_speed_mps) <= 1.0 and float(td.horizontal_speed_mps) <= 0.5
    assert math.degrees(float(td.tilt_rad)) <= 5.0 and 650.0 <= float(td.time_s) <= 850.0
    # the LGC switched programs on its own: descent until touchdown, then 2 (program 3 beside it)
    prog = tel["lgc.program"]
    landed = tel["true.landed"] > 0.5
    k_td = int(np.argmax(landed))
    k_p2 = int(np.argmax(prog == 2.0))                 # landing confirmed at the cycle after ENGINE STOP
    assert np.all(prog[:k_p2] == 0.0) and np.all(prog[k_p2:] == 2.0) and k_td <= k_p2 <= k_td + 3
    # the stay: the lift-off at the window centre planned at least 21.6 h after touchdown
    t_lo = float(s.lgc.ascent.planned_liftoff_s)
    k_off = k_td + int(np.argmax(~landed[k_td:]))
    assert t_lo >= float(td.time_s) + 21.6 * 3600.0 and abs(t[k_off] - t_lo) <= 4.0
    assert t_lo < float(td.time_s) + 21.6 * 3600.0 + 2.2 * 3600.0        # the next window, within a CSM orbit
    assert float(s.mission.skip_s) > 20.0 * 3600.0 and landed[k_off - 1]
    assert float(s.lgc.rendezvous.stage) >= 2.0                         # program 3 in its terminal phase
    # station-keeping beside the CSM, RCS left
    r = np.array([tel[f"true.position_{a}_m"][-1] for a in "xyz"])
    v = np.array([tel[f"true.velocity_{a}_mps"][-1] for a in "xyz"])
    cr = np.array([tel[f"csm.position_{a}_m"][-1] for a in "xyz"])
    cv = np.array([tel[f"csm.velocity_{a}_mps"][-1] for a in "xyz"])
    rho, rho_dot = cr - r, cv - v
    rng = np.linalg.norm(rho)
    assert rng <= 150.0, rng
    assert abs(rho @ rho_dot / rng) <= 0.3
    assert tel["rcs.propellant_kg"][-1] > 0.0
    # one summary with the touchdown and the rendezvous figures
    summ = summarize("mission", "", reason, tel, b.params, s)
    for key in ("touchdown_time_s", "miss_m", "touchdown_vertical_speed_mps", "liftoff_time_s", "cutoff_time_s",
                "final_range_m", "final_range_rate_mps", "rendezvous_delta_v_mps", "corrections",
                "rcs_propellant_left_kg", "surface_stay_s", "time_skipped_s", "final_docking_target_range_m"):
        assert key in summ, key
    assert abs(summ["final_range_m"] - rng) < 1e-6 and abs(summ["miss_m"] - miss) < 2.0
    # the RR ranges the transponder on the CSM's local-horizontal body (CSM-3): the reading of the
    # sample at record k − 1's instant (2-s records on the LGC's sampling frames) against numpy
    d = np.asarray(b.state.csm.attitude.transponder_body_m)
    ks = [k for k in range(1, len(t)) if tel["rr.true_range_m"][k] > 0.0 and tel["csm.range_m"][k - 1] < 20_000.0]
    assert len(ks) > 100
    for k in ks[::25]:
        cq = _quat_to_dcm_np(np.array([tel[f"csm.attitude_q_{a}"][k - 1] for a in "wxyz"]))
        c_r = np.array([tel[f"csm.position_{a}_m"][k - 1] for a in "xyz"])
        l_r = np.array([tel[f"true.position_{a}_m"][k - 1] for a in "xyz"])
        assert abs(tel["rr.true_range_m"][k] - np.linalg.norm(c_r + cq.T @ d - l_r)) < 1e-3


@pytest.mark.parametrize("mode", ["inertial", "local-horizontal"])
def test_visual_csm_model_shows_the_csm_attitude_state(mode):
    from lemsim.displays.visual import csm_attitude
    from lemsim.vehicle.csm import csm_state_at
    data = dict(SKIP_SCENARIO, csm=dict(SKIP_SCENARIO["csm"], attitude={"mode": mode, "pitch_deg": 30.0,
                                                                         "yaw_deg": -20.0, "roll_deg": 75.0}))
    data["lgc"] = dict(data["lgc"], ascent_launch_window=False, ascent_mode="insertion")
    data.pop("mission")
    b = scenario.build(scenario.parse(data))
    vp, c = b.params.visual, b.state.csm
    # at the epoch the body is the given FDAI attitude relative to the CSM's LVLH
    lvlh = np.asarray(frames.lvlh_from_m(c.position_m, c.velocity_mps))
    want0 = np.asarray(frames.body_dcm(math.radians(30.0), math.radians(-20.0), math.radians(75.0))) @ lvlh
    for t in (0.0, 1500.0):
        r, v = csm_state_at(c, t)
        g_vis = np.asarray(csm_attitude(vp.csm_attitude_mode, vp.csm_attitude_rad, r, v))
        g_csm = np.asarray(csm_body_from_m(c.attitude, r, v))
        assert np.allclose(g_vis, g_csm, atol=1e-12)
        if t == 0.0 or mode == "inertial":
            assert np.allclose(g_csm, want0, atol=1e-12)


def test_a_missions_snapshot_is_headed_by_its_records_time_and_a_resume_counts_its_own_frames(tmp_path):
    """A snapshot after the time skip (6 s flown) is the record of 6 s + the skip from the epoch:
    its header, its file name and the resumed run's ``resumed_at_s`` say that time (they said 6);
    the resumed run's real-time factor counts the frames it flew itself (2 s), not the time
    before its snapshot."""
    import copy

    from lemsim import api
    from lemsim.sim import snapshot as snapshot_mod
    from lemsim.sim.provenance import to_toml

    d = copy.deepcopy(SKIP_SCENARIO)
    d["run"]["duration_s"] = 8.0
    path = tmp_path / "skip-test.toml"
    path.write_text(to_toml(d))
    res = api.run_scenario(path, out_dir=tmp_path / "runs", write_report=False, snapshot_at=(6.0,),
                           handle_signals=False)
    t = np.asarray(res.telemetry["time_s"])
    assert t[-1] > 10_000.0                                   # the skip happened before 6 s of flight
    snaps = list((res.out_dir / "snapshots").glob("*.lemsnap"))
    assert len(snaps) == 1
    header, _, arrays = snapshot_mod.read(snaps[0])
    t6 = float(t[6])                                          # the 7th record: 6 s flown
    assert header["time_s"] == pytest.approx(t6) and snaps[0].name == f"t{t6:g}.lemsnap"
    again = api.run_scenario(path, out_dir=tmp_path / "runs", write_report=False, resume=snaps[0],
                             handle_signals=False)
    assert again.summary["resumed_at_s"] == pytest.approx(t6)
    assert again.summary["real_time_factor"] * again.summary["wall_time_s"] == pytest.approx(2.0)
