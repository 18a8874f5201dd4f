"""The executive: batches equal single runs, determinism, NaN reporting, touchdown, telemetry."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lemsim
from lemsim import frames
from lemsim.pytree import replace
from lemsim.sim import scenario, telemetry
from lemsim.sim.run import NonFiniteError, RunConfig, chunk_function, initial_telemetry, run, run_batch
from lemsim.sim.state import Inputs
from lemsim.world import moon
from lemsim.world.gravity import spherical_gravity

ROOT = Path(__file__).resolve().parents[1]


def _doi_short():
    built = scenario.build(scenario.load("doi"))
    return built.params, built.state


def _dispersed(p, s, k):
    """Run k: a different DOI throttle, start time and initial attitude rate."""
    seq = replace(p.sequencer, throttle=p.sequencer.throttle.at[1].set(0.30 + 0.05 * k),
                  start_s=p.sequencer.start_s + 0.5 * k)
    lem = replace(s.lem, omega_body_radps=jnp.array([0.0, 1e-3 * k, -2e-4 * k]))
    return replace(p, sequencer=seq), replace(s, lem=lem)


@pytest.mark.skipif(not lemsim.BITWISE_BATCHES, reason="LEMSIM_FAST_MATH=1 allows last-bit differences")
def test_vmapped_batch_equals_runs_one_by_one_bit_for_bit():
    p, s = _doi_short()
    runs = [_dispersed(p, s, k) for k in range(4)]
    pb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[r[0] for r in runs])
    sb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[r[1] for r in runs])
    _, tel_b = run_batch(pb, sb, frames_per_record=30, records=100, records_per_chunk=50)
    fn = chunk_function(30, 50)
    for k, (pk, sk) in enumerate(runs):
        s1, t1 = fn(pk, sk, Inputs.none())
        _, t2 = fn(pk, s1, Inputs.none())
        for name in ("true.position_x_m", "true.velocity_z_mps", "true.attitude_q_w",
                     "dps.propellant_kg", "true.delta_v_mps"):
            single = np.concatenate([np.asarray(t1[name]), np.asarray(t2[name])])
            assert np.array_equal(single, tel_b[name][k]), (k, name)
    # the dispersion did something
    assert not np.array_equal(tel_b["true.delta_v_mps"][0], tel_b["true.delta_v_mps"][3])


@pytest.mark.skipif(not lemsim.BITWISE_BATCHES, reason="LEMSIM_FAST_MATH=1 allows last-bit differences")
def test_a_batch_with_imu_noise_equals_the_runs_one_by_one():
    """The IMU's random-walk σ, equal across a batch, are shared by it (sim.run
    ELEMENTWISE_VECTORS: the noise draws stay a real branch instead of a select, and a noiseless
    batch — every other batch test — skips them): each member still draws its own noise from its
    own PRNG key, bit for bit as its run alone, and the noise does move the platform. (A
    dispersed σ keeps the batch axis: the select the batches always had.) The single-run chunk
    is the one ``test_vmapped_batch_equals_runs_one_by_one_bit_for_bit`` compiled."""
    p, s = _doi_short()
    gyro = replace(p.imu.gyro, angle_random_walk_rad_per_rts=jnp.full(3, 3e-6))
    accel = replace(p.imu.accel, velocity_random_walk_mps_per_rts=jnp.full(3, 3e-5))
    p = replace(p, imu=replace(p.imu, gyro=gyro, accel=accel))
    runs = [(p, replace(s, imu=replace(s.imu, key=jax.random.key_data(jax.random.key(11 + k)))))
            for k in range(2)]
    pb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[r[0] for r in runs])
    sb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[r[1] for r in runs])
    _, tel_b = run_batch(pb, sb, frames_per_record=30, records=50)
    fn = chunk_function(30, 50)
    for k, (pk, sk) in enumerate(runs):
        _, t1 = fn(pk, sk, Inputs.none())
        for name in ("imu.misalignment_x_arcsec", "imu.drift_psi_rad", "pipa.v_x_mps", "true.attitude_q_w"):
            assert np.array_equal(np.asarray(t1[name]), tel_b[name][k]), (k, name)
    mis = tel_b["imu.misalignment_x_arcsec"]
    assert np.all(np.abs(mis[:, -1]) > 0.0) and mis[0, -1] != mis[1, -1]   # noise, each its own


def test_same_scenario_and_seed_give_identical_telemetry():
    p, s = _doi_short()
    cfg = RunConfig(frames_per_record=30, records_per_chunk=50, duration_s=150.0)
    _, _, a = run(p, s, cfg)
    _, _, b = run(p, s, cfg)
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(a[k], b[k]), k


def test_nan_stops_the_run_naming_frame_subsystem_and_channel():
    p, s = _doi_short()
    # a corrupt throttle for the second burn (starts at 75 s = frame 1500)
    p = replace(p, sequencer=replace(p.sequencer, throttle=p.sequencer.throttle.at[1].set(jnp.nan)))
    cfg = RunConfig(frames_per_record=30, records_per_chunk=50, duration_s=200.0)
    with pytest.raises(NonFiniteError) as info:
        run(p, s, cfg)
    err = info.value
    assert err.frame == 1501          # the first frame that ends with the bad throttle
    assert "dps.throttle" in err.channels and "dps" in err.subsystems
    assert "frame 1501" in str(err) and "dps" in str(err)


def test_free_fall_touchdown_speed_and_landed_state_stays_put():
    built = scenario.build(scenario.load("surface"))
    p, s = replace(built.params, gravity=spherical_gravity()), built.state   # g = μ/r² below
    height = 20.0
    # lift the landed vehicle 20 m straight up, at rest relative to the surface, free
    rot = p.moon
    s_from_m0 = np.asarray(rot.s_from_m0)
    w_m = s_from_m0.T @ np.asarray(rot.omega_s_radps)
    r = np.asarray(s.lem.position_m)
    up = r / np.linalg.norm(r)
    r_new = r + height * up
    lem = replace(s.lem, position_m=jnp.asarray(r_new), velocity_mps=jnp.asarray(np.cross(w_m, r_new)))
    s = replace(s, lem=lem, landed=jnp.asarray(0.0))
    cfg = RunConfig(frames_per_record=1, records_per_chunk=50, duration_s=60.0)
    final, reason, tel = run(p, s, cfg)
    assert reason == "touchdown"
    g_moon = float(p.mu_m3ps2) / (np.linalg.norm(r) ** 2)
    v_expected = np.sqrt(2.0 * g_moon * height)
    dt = float(p.dt_s)
    td = final.touchdown
    # contact is detected at the end of the frame in which it happens: ≤ one frame of gravity late
    assert v_expected - 1e-6 <= float(td.vertical_speed_mps) <= v_expected + g_moon * dt
    assert float(td.horizontal_speed_mps) < 1e-3
    t_expected = np.sqrt(2.0 * height / g_moon)
    assert t_expected <= float(td.time_s) <= t_expected + dt + 1e-9

    # then ten minutes landed: the CG stays fixed in the S-frame while the Moon turns
    # (a run's duration is its end time from the epoch: ten minutes after the state it starts from)
    cfg = RunConfig(frames_per_record=200, records_per_chunk=50, duration_s=float(final.frame) * dt + 600.0,
                    stop_on_touchdown=False)
    _, _, tel2 = run(p, final, cfg)
    lat, lon = tel2["true.latitude_deg"], tel2["true.longitude_deg"]
    assert np.ptp(lat) < 1e-9 and np.ptp(lon) < 1e-9
    assert np.ptp(tel2["true.altitude_m"]) < 1e-6
    assert np.max(np.abs(tel2["true.altitude_m"])) < 1e-6
    # and it moves through the M-frame with the Moon's rotation
    moved = np.hypot(np.ptp(tel2["true.position_x_m"]), np.ptp(tel2["true.position_y_m"]))
    assert moved == pytest.approx(np.linalg.norm(r) * moon.ROTATION_RATE_RADPS * 600.0, rel=0.05)


def test_step_telemetry_has_exactly_the_registered_channels():
    p, s = _doi_short()
    names = set(initial_telemetry(p, s).keys())
    assert names == {c.name for c in telemetry.all_channels()}


def test_docs_telemetry_matches_the_registry():
    assert (ROOT / "docs" / "telemetry.md").read_text() == telemetry.markdown()


def test_lvlh_attitude_channel_reads_back_the_scenario_attitude():
    p, s = _doi_short()
    tel = initial_telemetry(p, s)
    assert float(tel["true.pitch_deg"]) == pytest.approx(90.0, abs=1e-9)
    assert abs(float(tel["true.roll_deg"])) == pytest.approx(180.0, abs=1e-9)


@pytest.mark.parametrize("name", ["descent", "ascent-intercept", "doi-lgc", "rendezvous"])
def test_a_frame_keeps_every_state_leaf_type(name):
    """The step returns every state leaf with the dtype, shape and weak/strong type it got: a
    leaf that comes back weakly typed (``4.0 * flag``) makes the chunk's output differ in type
    from its input, so the next chunk call traces and lowers the whole run again."""
    from lemsim.sim.step import step

    built = scenario.build(scenario.load(name))
    out = jax.eval_shape(step, built.params, built.state, Inputs.none())
    changed = []
    for (kp, a), b in zip(jax.tree_util.tree_flatten_with_path(built.state)[0], jax.tree_util.tree_leaves(out)):
        ta = jax.typeof(a)
        if (ta.dtype, ta.shape, ta.weak_type) != (b.dtype, b.shape, b.weak_type):
            changed.append(f"{jax.tree_util.keystr(kp)}: {ta} -> {b}")
    assert not changed, changed



@pytest.mark.parametrize("name", ["descent", "rendezvous"])
def test_frames_run_in_lgc_segments_equal_the_frames_stepped_one_by_one(name):
    """``step.advance`` runs the frames from one LGC sampling frame to the next as one segment
    (the sampling stage once, then the rest of each frame); stepping ``step`` frame by frame (the
    sampling stage's branch tried in every frame) must give the same state, bit for bit — here
    from a start between two samples to an end between two others, across three sampling frames:
    the descent with event rows acting (a crew click, counted and cleared at a sample; a
    conditional row), the rendezvous with its radar's antenna driven in every frame (by the stage
    in the sampling ones) and read at the samples."""
    from lemsim.sim.step import advance, step
    from lemsim.sim.state import time_s

    data = scenario.load(name).model_dump()
    if name == "descent":
        built0 = scenario.build(scenario.parse(data))
        t0 = float(time_s(built0.params, built0.state))
        data["events"] = [{"at_s": t0 + 1.3, "crew": {"rod_clicks": 2.0}},
                          {"when": "lgc.altitude_m < 1e9", "repeat": "while", "crew": {"ttca_x": 0.0}}]
    built = scenario.build(scenario.parse(data))
    p, s0, u = built.params, built.state, Inputs.none()
    period = int(round(2.0 / float(p.dt_s)))
    assert int(s0.frame) % period == 0
    n1, n2 = 7, 3 * period - 4                 # 7 frames, then across three samples to mid-cycle
    one_by_one = jax.jit(lambda p, s, n: jax.lax.fori_loop(0, n, lambda _, x: step(p, x, u), s))
    segments = jax.jit(lambda p, s, n: advance(p, s, u, n))
    ref = one_by_one(p, s0, n1 + n2)
    got = segments(p, segments(p, s0, n1), n2)
    assert int(got.frame) == int(s0.frame) + n1 + n2
    bad = [jax.tree_util.keystr(k) for (k, a), b in zip(jax.tree_util.tree_flatten_with_path(ref)[0],
                                                         jax.tree_util.tree_leaves(got))
           if not np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)]
    assert not bad, bad
    # the LGC cycled; the rows acted (the timed one once, the conditional one in every frame); the
    # radar's antenna moved and its reading changed
    assert not np.array_equal(np.asarray(ref.lgc.nav.position_m), np.asarray(s0.lgc.nav.position_m))
    if name == "descent":
        np.testing.assert_array_equal(np.asarray(ref.switches.fired), [1.0, n1 + n2])
    else:
        moved = [not np.array_equal(np.asarray(a), np.asarray(b)) for a, b in
                 zip(jax.tree_util.tree_leaves(ref.sensors.rr_state), jax.tree_util.tree_leaves(s0.sensors.rr_state))]
        read = [not np.array_equal(np.asarray(a), np.asarray(b)) for a, b in
                zip(jax.tree_util.tree_leaves(ref.sensors.rr), jax.tree_util.tree_leaves(s0.sensors.rr))]
        assert any(moved) and any(read), (moved, read)


def test_a_sampling_frame_drives_the_rendezvous_radar_antenna_once():
    """In an LGC sampling frame the sampling stage drives the rendezvous radar's antenna (the
    reading needs the frame's pointing) and the rest of the frame must not drive it again: the
    antenna after the frame is one drive (RR-3, RR-4) of the frame's start — the LEM's true state,
    the CSM's transponder and the LGC's designate — toward the designate, written out here."""
    from lemsim.sim import sensors
    from lemsim.sim.state import time_s
    from lemsim.sim.step import step
    from lemsim.vehicle.csm import csm_point, csm_state_at

    built = scenario.build(scenario.load("rendezvous"))
    p, s, u = built.params, built.state, Inputs.none()
    step_j = jax.jit(step)
    for _ in range(200):                       # 10 s in: the antenna is slewing to the CSM
        s = step_j(p, s, u)
    assert int(s.frame) % int(round(2.0 / float(p.dt_s))) == 0          # a sampling frame
    out = step_j(p, s, u)
    t = time_s(p, s)
    csm_r, csm_v = csm_state_at(s.csm, t - s.csm.time_since_epoch_s, p.mu_m3ps2)
    csm_r, csm_v = csm_point(s.csm.attitude, csm_r, csm_v, s.csm.attitude.transponder_body_m)
    cmd = s.lgc.rendezvous.rr_cmd_rad
    once = sensors.rendezvous_radar_drive(p.rendezvous_radar, s.sensors, s.lem.position_m, s.lem.velocity_mps,
                                          frames.quat_to_dcm(s.lem.attitude_q), csm_r, csm_v, cmd[0], cmd[1],
                                          p.dt_s).rr_state
    for a, b, c in zip(jax.tree_util.tree_leaves(out.sensors.rr_state), jax.tree_util.tree_leaves(once),
                       jax.tree_util.tree_leaves(s.sensors.rr_state)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-15)
    assert any(not np.array_equal(np.asarray(b), np.asarray(c)) for b, c in
               zip(jax.tree_util.tree_leaves(once), jax.tree_util.tree_leaves(s.sensors.rr_state)))


def test_a_run_whose_end_time_falls_inside_a_chunk_ends_there():
    """The end time 7.3 s is 73 records of 0.1 s: the second 50-record chunk has 23 left. ``run``
    returns the state of its last record (frame 146, not the chunk's 200), so an event due at
    7.35 s has not fired; ``run_batch`` ends its members there too."""
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from mc_scenarios import hop

    from lemsim.sim.run import run_batch, split_batch  # noqa: F401

    d = hop(duration_s=7.3)
    d["events"] = [{"at_s": 7.35, "crew": {"engine_stop": 1.0}}]
    b = scenario.build(scenario.parse(d))
    cfg = b.config
    assert (cfg.frames_per_record, cfg.records_per_chunk) == (2, 50)
    s_end, reason, tel = run(b.params, b.state, cfg)
    assert reason == "end time"
    assert int(tel["frame"][-1]) == 146 and int(s_end.frame) == 146
    assert float(s_end.switches.fired[0]) == 0.0                      # 7.35 s is after the end
    np.testing.assert_array_equal(np.asarray(s_end.lem.position_m),
                                  [tel[f"true.position_{a}_m"][-1] for a in "xyz"])
    builts = [scenario.build(scenario.parse(hop(sink_mps=v, duration_s=30.0))) for v in (1.0, 1.3, 1.6)]
    stack = lambda *x: jnp.stack(x)  # noqa: E731
    sb, tb = run_batch(jax.tree_util.tree_map(stack, *[x.params for x in builts]),
                       jax.tree_util.tree_map(stack, *[x.state for x in builts]), 2, 73, records_per_chunk=50)
    assert np.all(np.asarray(sb.frame) == 146) and np.all(tb["frame"][:, -1] == 146)


def test_a_run_flies_no_record_after_its_end_and_a_batch_holds_each_member_there():
    """``sim.run.records_to_end``: once a record meets an end condition the run flies no further
    records, so ``run`` returns the state of its touchdown record (its frame counter too), not the
    chunk's end; in a batch whose members touch down in different records (two in one chunk, one in
    the next, flown with the first two marked ended) each member holds there, its state equal to its
    run alone bit for bit (but the frame counter the batch shares), its codes naming its own
    touchdown record and its held records repeating it."""
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from mc_scenarios import hop

    from lemsim.sim.run import END_TOUCHDOWN, batch_chunk_function, split_batch, stops_of

    builts = [scenario.build(scenario.parse(hop(sink_mps=v, duration_s=30.0))) for v in (1.0, 1.3, 1.6)]
    cfg = builts[0].config                              # 10 records a second, 50 to a chunk
    singles = []
    for b in builts:
        s_end, reason, tel = run(b.params, b.state, cfg)
        assert reason == "touchdown"
        assert int(s_end.frame) == int(tel["frame"][-1])
        assert int(s_end.frame) % (cfg.records_per_chunk * cfg.frames_per_record) != 0    # not a chunk's end
        singles.append(s_end)
    stack = lambda *x: jnp.stack(x)  # noqa: E731
    p, batched = split_batch(jax.tree_util.tree_map(stack, *[b.params for b in builts]))
    sb = jax.tree_util.tree_map(stack, *[b.state for b in builts])
    sb = replace(sb, frame=sb.frame[0])
    fn = batch_chunk_function(cfg.frames_per_record, cfg.records_per_chunk, batched)
    ended = np.zeros(3, bool)
    codes, tels = [], []
    while not ended.all():
        assert len(codes) < 6
        sb, tel, ends = fn.to_end(p, sb, Inputs.none(), stops_of(cfg), ended)
        ended |= np.any(np.asarray(ends) > 0, axis=1)
        codes.append(np.asarray(ends))
        tels.append({k: np.asarray(v) for k, v in tel.items()})
    codes = np.concatenate(codes, axis=1)
    t_frame = np.concatenate([t["frame"] for t in tels], axis=1)
    x_pos = np.concatenate([t["true.position_x_m"] for t in tels], axis=1)
    k_end = [int(np.nonzero(codes[i])[0][0]) for i in range(3)]
    assert all(codes[i, k_end[i]] == END_TOUCHDOWN and np.count_nonzero(codes[i]) == 1 for i in range(3))
    rpc = cfg.records_per_chunk                         # two end in one chunk, one in a later one
    assert len(set(k_end)) == 3 and len({k // rpc for k in k_end}) == 2, k_end
    for i in range(3):
        assert int(t_frame[i, k_end[i]]) == int(singles[i].frame)      # the single run ended there
        assert np.all(x_pos[i, k_end[i]:] == x_pos[i, k_end[i]])      # held after it
        for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(singles[i]), jax.tree_util.tree_leaves(sb)):
            if jax.tree_util.keystr(path) != ".frame":
                assert np.array_equal(np.asarray(a), np.asarray(b)[i], equal_nan=True), (i, jax.tree_util.keystr(path))


def test_a_fall_onto_raised_terrain_below_a_higher_peak_touches_down_on_it_alone_and_in_a_batch():
    """The contact test looks at the terrain under the LEM only within ``step.CONTACT_SEARCH_M``
    of the grid's highest point (above it no contact is possible). A free fall from 300 m above a
    100-m plateau whose grid also holds a 300-m peak and the sphere itself (the search starts 50 m
    into the fall) touches
    down on the plateau at the free-fall time and speed of the 300-m drop, the contact point on the
    plateau; a batch of that fall and a 40-m one (searching from the start) equals the two runs
    one by one, record by record."""
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from mc_scenarios import drop

    from lemsim.sim.step import CONTACT_SEARCH_M
    from lemsim.world.terrain import grid_terrain

    plateau, peak = 100.0, 300.0
    builts = [scenario.build(scenario.parse(drop(height_m=h, sink_mps=0.0, drift_mps=(0.0, 0.0))))
              for h in (400.0, 140.0)]
    p0 = builts[0].params
    r_s = np.asarray(p0.moon.s_from_m0) @ np.asarray(builts[0].state.lem.position_m)
    lat, lon = np.arctan2(r_s[2], np.hypot(r_s[0], r_s[1])), np.arctan2(r_s[1], r_s[0])
    # the grid starts 170 m north and east of the LEM, so its first point, the plateau, holds under it
    # (clamped); the peak is 17 km east, the reference sphere (height 0) 17 km north
    ground = grid_terrain([[plateau, peak], [0.0, peak]], lat + 1e-4, 0.01, lon + 1e-4, 0.01)
    runs = [(replace(b.params, terrain=ground, gravity=spherical_gravity()), b.state) for b in builts]
    p, s = runs[0]
    h0 = float(initial_telemetry(p, s)["true.altitude_m"])    # the body origin above the plateau
    assert h0 - CONTACT_SEARCH_M > peak - plateau - 10.0 and h0 < peak       # the search opens mid-fall
    cfg = RunConfig(frames_per_record=2, records_per_chunk=50, duration_s=30.0)
    final, reason, _ = run(p, s, cfg)
    assert reason == "touchdown"
    mu, radius = float(p.mu_m3ps2), float(p.terrain.reference_radius_m)
    r_td = radius + plateau
    g_mid = mu / (r_td + 0.5 * h0) ** 2
    t_fall = np.sqrt(2.0 * h0 / g_mid)                       # uniform g at mid-height: ≤ 3 ms off here
    v_fall = np.sqrt(2.0 * mu * (1.0 / r_td - 1.0 / (r_td + h0)))
    dt = float(p.dt_s)
    td = final.touchdown
    assert t_fall - 0.005 <= float(td.time_s) <= t_fall + dt
    assert v_fall - 1e-3 <= float(td.vertical_speed_mps) <= v_fall + mu / r_td ** 2 * dt
    # the recorded point is the CG's at the contact instant: the CG's height over the body origin above it
    cg_over_origin = np.linalg.norm(r_s) - (r_td + h0)
    assert 0.5 < cg_over_origin < 5.0
    assert abs(np.linalg.norm(np.asarray(td.position_s_m)) - (r_td + cg_over_origin)) < 1e-3

    pb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[r[0] for r in runs])
    sb = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[r[1] for r in runs])
    records = 250                                              # 25 s: both on the plateau
    _, tel_b = run_batch(pb, sb, frames_per_record=2, records=records, records_per_chunk=50)
    fn = chunk_function(2, 50)
    for k, (pk, sk) in enumerate(runs):
        parts = []
        for _ in range(records // 50):
            sk, tel = fn(pk, sk, Inputs.none())
            parts.append(tel)
        for name in parts[0]:
            single = np.concatenate([np.asarray(t[name]) for t in parts])
            assert np.array_equal(single, tel_b[name][k], equal_nan=True), (k, name)
    landed = tel_b["true.landed"]
    assert landed[0, -1] == 1.0 and landed[1, -1] == 1.0 and np.argmax(landed[1]) < np.argmax(landed[0])


def test_every_test_docs_equations_md_cites_exists():
    """docs/equations.md maps each equation id to a function and its tests: every
    ``test_file.py::test_name`` it cites is a test function of that file (a renamed or removed
    test leaves a row citing nothing)."""
    import re

    doc = (ROOT / "docs" / "equations.md").read_text()
    refs = set(re.findall(r"(test_[a-z0-9_]+\.py)::(test_[A-Za-z0-9_]+)", doc))
    assert len(refs) > 200
    missing = [f"{f}::{t}" for f, t in sorted(refs)
               if not (ROOT / "tests" / f).exists()
               or not re.search(rf"^def {t}\b", (ROOT / "tests" / f).read_text(), re.M)]
    assert not missing, missing


def test_a_non_finite_radar_reading_is_blamed_on_the_radar_not_on_the_lgc_that_reads_it():
    """The sampling stage reads the landing and rendezvous radars before the LGC's cycle uses
    them, so a NaN born in a radar reaches the LGC's channels in the same frame: the radar is
    named first (STEP_ORDER had no ``rr`` and put ``lr`` after ``lgc``)."""
    from lemsim.sim.run import NonFiniteError

    err = NonFiniteError(7, 0.35, ["lgc.altitude_m", "rdv.stage", "rr.range_m"])
    assert err.subsystems == ["rr", "lgc", "rdv"]
    assert NonFiniteError(7, 0.35, ["lgc.altitude_m", "lr.slant_range_m"]).subsystems[0] == "lr"
