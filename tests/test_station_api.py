"""The instructor station's engine and API (``lemsim serve``): HTTP through FastAPI's TestClient
and a real uvicorn on 127.0.0.1, the WebSocket stream, freeze, snapshot/restore, malfunctions,
hostile messages, and the recorded telemetry against a batch run of the same frames.

One engine (the short ``rendezvous-view`` coast, compiled once) serves the whole module; each
test starts from a reset.
"""

from __future__ import annotations

import json
import socket
import threading
import time

import numpy as np
import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

from fastapi.testclient import TestClient  # noqa: E402

from lemsim.sim import scenario as scenario_mod  # noqa: E402
from lemsim.sim.provenance import run_metadata  # noqa: E402
from lemsim.sim.recorder import read, read_metadata  # noqa: E402
from lemsim.sim.run import RunConfig, run  # noqa: E402
from lemsim.station.engine import CommandError, Engine, crew_slots, replay, timeline_scenario  # noqa: E402
from lemsim.station.server import create_app, serve  # noqa: E402

SCENARIO = "rendezvous-view"


@pytest.fixture(scope="module")
def engine(tmp_path_factory):
    e = Engine(SCENARIO, out_dir=tmp_path_factory.mktemp("station"), rate="max").start()
    yield e
    e.stop()


@pytest.fixture(scope="module")
def client(engine):
    with TestClient(create_app(engine)) as c:
        yield c


def _reset(client):
    r = client.post("/api/reset", json={})
    assert r.status_code == 200, r.text
    return r.json()


def _run_until(client, t_s, rate="max", timeout=60.0):
    """Run until the simulated time passes ``t_s``, then freeze; the frozen status."""
    assert client.post("/api/run", json={"rate": rate}).status_code == 200
    deadline = time.monotonic() + timeout
    while client.get("/api/status").json()["sim_time_s"] < t_s:
        assert time.monotonic() < deadline, "the simulation did not advance"
        time.sleep(0.02)
    r = client.post("/api/freeze")
    assert r.status_code == 200
    return r.json()


def _malfunction_setting(client, path, value):
    """The catalogue's entry with the fewest leaves that sets ``path`` to ``value`` (whatever the
    catalogue calls it, and whether it is the registry or the stand-in)."""
    cat = client.get("/api/malfunctions").json()["catalogue"]
    hits = sorted((len(m["values"]), m["name"]) for m in cat if m["values"].get(path) == value)
    assert hits, f"the catalogue has no entry setting {path} = {value}"
    return hits[0][1]


def test_status_and_reset(client, engine):
    s = _reset(client)
    for key in ("mode", "sim_time_s", "scenario", "rate", "frame_time_p50_ms", "frame_time_p99_ms"):
        assert key in s
    assert s["mode"] == "init" and s["scenario"] == SCENARIO and s["sim_time_s"] == 0.0
    # the chunk is a whole number of base frames dividing the scenario's record interval
    built = engine.built
    assert built.config.frames_per_record % s["frames_per_chunk"] == 0
    assert s["chunk_s"] == pytest.approx(s["frames_per_chunk"] / engine.scn.run.base_rate_hz)


def test_freeze_stops_sim_time_within_one_frame(client, engine):
    _reset(client)
    frozen = _run_until(client, 3.0)
    assert frozen["mode"] == "freeze"
    t1 = frozen["sim_time_s"]
    time.sleep(0.5)
    s = client.get("/api/status").json()
    assert s["sim_time_s"] == t1                     # nothing ran after the freeze answered
    assert engine.latest["time_s"] == pytest.approx(t1, abs=1e-9)   # the displays show that frame
    # the frozen time is a chunk boundary: a whole number of base frames
    assert s["frame"] == round(t1 * engine.scn.run.base_rate_hz)
    assert s["frame_time_p50_ms"] is not None and s["frame_time_p99_ms"] >= s["frame_time_p50_ms"]


def test_snapshot_restore_resumes_bit_for_bit(client, engine):
    _reset(client)
    name = _malfunction_setting(client, "imu.cdu.b51_mg_cdu_fail", 1.0)
    assert client.post("/api/malfunctions", json={"action": "insert", "name": name}).status_code == 200
    a = _run_until(client, 4.0)
    r = client.post("/api/snapshot", json={"name": "A"})
    assert r.status_code == 200 and r.json()["name"] == "A" and r.json()["file"].endswith(".lemsnap")
    assert any(x["name"] == "A" for x in client.get("/api/snapshots").json()["snapshots"])
    first = _run_until(client, 12.0)
    seg1 = first["recording"]
    # change the parameters after the snapshot: the restore must bring the malfunction back
    assert client.post("/api/malfunctions", json={"action": "remove", "name": name}).status_code == 200
    r = client.post("/api/restore", json={"name": "A"})
    assert r.status_code == 200 and r.json()["mode"] == "freeze"
    assert r.json()["sim_time_s"] == a["sim_time_s"] and name in r.json()["active_malfunctions"]
    second = _run_until(client, 12.0)
    seg2 = second["recording"]
    assert seg1 != seg2
    client.post("/api/reset", json={})                  # closes the segment (footer written)
    t1, t2 = read(seg1 + "/telemetry.parquet"), read(seg2 + "/telemetry.parquet")
    assert t2["time_s"][0] == pytest.approx(a["sim_time_s"])
    common = np.intersect1d(t1["time_s"], t2["time_s"])
    assert common.size >= 7
    i1 = np.searchsorted(t1["time_s"], common)
    i2 = np.searchsorted(t2["time_s"], common)
    assert t2["cdu.b51_mg_fail"][i2].min() == 1.0       # the malfunction is back in
    differ = [k for k in t1 if not np.array_equal(t1[k][i1], t2[k][i2])]
    assert differ == [], f"the restored run differs in {differ[:5]}"
    # the snapshot was also written as a .lemsnap (sim/snapshot.py) holding the same state, and
    # the segment that starts at the restore names it: it replays bit for bit
    from lemsim.sim import snapshot as snapshot_mod

    snap = engine.snapshots["A"]
    _, from_file = snapshot_mod.restore(snap.file)
    import jax

    same = jax.tree_util.tree_map(lambda x, y: bool(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)),
                                  from_file.state, snap.state)
    assert all(jax.tree_util.tree_leaves(same))
    again = replay(seg2)
    assert [k for k in t2 if not np.array_equal(t2[k], again[k])] == []


def test_malfunction_insert_changes_telemetry_as_the_catalogue_says(client, engine):
    _reset(client)
    power = _malfunction_setting(client, "imu.psa.operate_power_available", 0.0)
    cdu = _malfunction_setting(client, "imu.cdu.b51_mg_cdu_fail", 1.0)
    _run_until(client, 1.0)
    v = engine.latest["values"]
    assert v["psa.b323_operate_28vdc"] == 1.0 and v["cdu.b51_mg_fail"] == 0.0 and v["cdu.b60_iss_cdu_fail"] == 0.0
    client.post("/api/malfunctions", json={"action": "insert", "name": power})
    client.post("/api/malfunctions", json={"action": "insert", "name": cdu})
    _run_until(client, 2.0)
    v = engine.latest["values"]
    # seed sheet L: B323 is "+28 VDC operate present"; the inserted CDU fail (B51) raises the
    # ISS CDU fail discrete B60 to the LGC
    assert v["psa.b323_operate_28vdc"] == 0.0
    assert v["cdu.b51_mg_fail"] == 1.0 and v["cdu.b60_iss_cdu_fail"] == 1.0
    assert set(client.get("/api/malfunctions").json()["active"]) == {power, cdu}
    client.post("/api/malfunctions", json={"action": "remove", "name": power})
    _run_until(client, 3.0)
    assert engine.latest["values"]["psa.b323_operate_28vdc"] == 1.0


def _batch(scn, t_end_s):
    """``lemsim run`` of ``scn`` to ``t_end_s``: its records at the scenario's record rate."""
    built = scenario_mod.build(scn)
    cfg = RunConfig(built.config.frames_per_record, built.config.records_per_chunk, t_end_s)
    _, reason, tel = run(built.params, built.state, cfg)
    assert reason == "end time"
    return tel


def _differ(a, b, skip=()):
    return [k for k in a if k not in skip and not np.array_equal(a[k], b[k])]


def test_armed_malfunctions_act_at_their_frame(client, engine):
    """Armed on time (2.05 s: frame 41) and on a channel (csm.range_m <= its value at 3 s:
    frame 60), the malfunctions act from those frames: the recording equals, bit for bit, a
    batch run of the scenario with the same two ``[[events]]`` (the events' own rule), and a
    batch run with the time one a frame later differs."""
    dt = 1.0 / engine.scn.run.base_rate_hz
    _reset(client)
    _run_until(client, 3.0)
    hist = client.get("/api/history", params={"channel": ["csm.range_m"], "span_s": 100.0}).json()
    r = dict(zip(hist["time_s"], hist["csm.range_m"]))
    assert r[1.0] > r[2.0] > r[3.0]                        # closing on the CSM
    jet = _malfunction_setting(client, "propulsion.rcs_jet_stuck_on[0]", 1.0)
    gyro = _malfunction_setting(client, "imu.gyro.fixed_drift_meru[1]", 100.0)
    _reset(client)
    a = client.post("/api/malfunctions", json={"action": "insert", "name": jet,
                                               "when": {"channel": "time_s", "op": ">=", "value": 2.05}})
    assert a.status_code == 200 and a.json()["armed"]["channel"] == "time_s"
    b = client.post("/api/malfunctions", json={"action": "insert", "name": gyro,
                                               "when": {"channel": "csm.range_m", "op": "<=", "value": r[3.0]}})
    assert b.status_code == 200
    end = _run_until(client, 5.0)
    assert sorted(end["active_malfunctions"]) == sorted([jet, gyro]) and end["armed"] == []
    client.post("/api/reset", json={})
    folder = end["recording"]
    tel = read(folder + "/telemetry.parquet")
    log = [json.loads(x) for x in open(folder + "/inputs.jsonl")][1:]
    assert [(e["frame"], e["label"]) for e in log] == [(41, f"insert {jet}"), (60, f"insert {gyro}")]
    n = len(tel["time_s"]) - 1
    data = scenario_mod.load(folder + "/scenario.toml").model_dump(mode="json", exclude_none=True)
    data["events"] = [{"at_s": 2.05, "insert": jet}, {"when": f"csm.range_m <= {r[3.0]!r}", "insert": gyro}]
    batch = _batch(scenario_mod.parse(data), n * dt * engine.frames_per_record)
    assert batch["sim.events_fired"][-1] == 2.0
    assert _differ(tel, batch, skip=("sim.events_fired",)) == []
    data["events"][0]["at_s"] = 2.1                        # one frame later: the body rates differ
    late = _batch(scenario_mod.parse(data), n * dt * engine.frames_per_record)
    assert "true.body_rate_x_degps" in _differ(tel, late)


def test_recorded_parquet_equals_a_batch_run_of_the_same_frames(client, engine):
    _reset(client)
    first = _run_until(client, 20.0)
    hist = client.get("/api/history", params={"channel": ["true.altitude_m"], "span_s": 10.0}).json()
    assert client.get("/api/history", params={"channel": ["no.such"]}).status_code == 404
    client.post("/api/reset", json={})
    path = first["recording"] + "/telemetry.parquet"
    tel = read(path)
    n = len(tel["time_s"]) - 1
    # the run folder's scenario.toml (the scenario with the station's crew slots) flown as
    # `lemsim run` flies it, and the built-in scenario itself: the same frames, bit for bit
    resolved = scenario_mod.load(first["recording"] + "/scenario.toml")
    assert len(resolved.crew.timeline) == len(crew_slots(resolved)) and resolved.name == SCENARIO
    for scn in (resolved, scenario_mod.load(SCENARIO)):
        built = scenario_mod.build(scn)
        cfg = RunConfig(built.config.frames_per_record, built.config.records_per_chunk,
                        n * built.config.frames_per_record * float(built.params.dt_s))
        _, reason, batch = run(built.params, built.state, cfg)
        assert reason == "end time" and len(batch["time_s"]) == n + 1 >= 20
        assert set(batch) == set(tel)
        differ = [k for k in batch if not np.array_equal(batch[k], tel[k])]
        assert differ == [], f"station and batch ({len(scn.crew.timeline)} timeline rows) differ in {differ[:5]}"
    scn = resolved
    # the instructor's charts start from the recorded records: the last 10 s of them
    last = tel["time_s"] >= tel["time_s"][-1] - 10.0
    assert hist["time_s"] == tel["time_s"][last].tolist() and hist["true.altitude_m"] == tel["true.altitude_m"][last].tolist()
    meta = read_metadata(path)
    want = run_metadata(scn)
    assert {k: meta[k] for k in want if k != "lemsim.git_commit"} == {k: v for k, v in want.items()
                                                                    if k != "lemsim.git_commit"}
    # the batch tools read it: lemsim plot
    from typer.testing import CliRunner

    from lemsim.cli import app

    out = CliRunner().invoke(app, ["plot", first["recording"], "true.altitude_m",
                                   "-o", first["recording"] + "/alt.png"])
    assert out.exit_code == 0, out.output


def _crew(ws, **msg):
    ws.send_text(json.dumps({"type": "crew", **msg}))
    ws.send_text(json.dumps({"type": "ping"}))
    while (m := ws.receive_json())["type"] != "pong":
        assert m["type"] != "error", m


def test_crew_inputs_are_recorded_and_replay_exactly(client, engine):
    """The crew's controls go into the crew slots (``crew.*``) only; the segment replays bit for
    bit, and flown as a ``[crew] timeline`` scenario (``timeline_scenario``) by ``lemsim run``
    gives the same telemetry bit for bit (``sim.events_fired`` counts the timeline's rows)."""
    _reset(client)
    with client.websocket_connect("/ws") as ws:
        assert ws.receive_json()["type"] == "hello"
        _run_until(client, 2.0)
        _crew(ws, throttle_manual=True, throttle=0.4, aca=[0, 0.5, 0])
        _run_until(client, 3.0)
        _crew(ws, ttca=[0, 0, 1], stage=True)
        mid = _run_until(client, 5.0)
        _crew(ws, aca=[0, 0, 0], throttle=0.0, ttca=[0, 0, 0])
        # the LGC's inputs: this scenario has none, so they are refused and nothing is recorded
        ws.send_text(json.dumps({"type": "crew", "abort": True}))
        while (m := ws.receive_json())["type"] == "event":     # the event log may come first
            pass
        assert m["type"] == "error" and "LGC" in m["error"]
    assert engine.inputs.manual == 0.0 and float(np.max(engine.inputs.rcs_request_s)) == 0.0
    end = _run_until(client, 8.0)
    assert mid["recording"] == end["recording"]
    v_end = engine.latest["values"]
    client.post("/api/reset", json={})
    folder = end["recording"]
    tel = read(folder + "/telemetry.parquet")
    log = [json.loads(x) for x in open(folder + "/inputs.jsonl")][1:]
    assert all(set(e) <= {"frame", "crew"} for e in log)
    crew = [e["crew"] for e in log]
    assert crew[0] == {"throttle_manual": 1.0, "throttle": 0.4, "aca_rate_x_degps": 0.0,
                       "aca_rate_y_degps": 10.0, "aca_rate_z_degps": 0.0}   # half deflection of 20 deg/s
    assert crew[1] == {"ttca_x": 0.0, "ttca_y": 0.0, "ttca_z": 1.0, "stage": 1.0}
    assert crew[2]["throttle"] == 0.0 and crew[2]["aca_rate_y_degps"] == 0.0 and crew[2]["ttca_z"] == 0.0
    # the attitude controller fired the jets directly (no LGC): a pitch rate from 2 s on, none before
    rate_y = tel["true.body_rate_y_degps"]
    assert np.all(rate_y[tel["time_s"] <= 2.0] == rate_y[0])
    assert abs(v_end["true.body_rate_y_degps"] - rate_y[0]) > 0.01
    # STAGE at 3 s: the descent stage (its dry mass and propellant) stays behind
    m = tel["true.mass_kg"]
    left = float(engine.built.params.mass.descent_dry_kg)
    assert np.all(m[tel["time_s"] <= 3.0] > m[-1] + left)
    again = replay(folder)
    assert _differ(tel, again) == []
    scn = timeline_scenario(folder)
    rows = len(scn.crew.timeline) - len(crew_slots(scn))
    assert rows == sum(len(c) for c in crew)
    batch = _batch(scn, tel["time_s"][-1])
    assert _differ(tel, batch, skip=("sim.events_fired",)) == []
    assert batch["sim.events_fired"][-1] == rows and tel["sim.events_fired"][-1] == 0.0


def test_websocket_frames_are_consistent(client, engine):
    _reset(client)
    chans = ["time_s", "frame", "true.position_x_m", "true.velocity_x_mps", "csm.range_m"]
    frames = []
    with client.websocket_connect("/ws") as ws:
        assert ws.receive_json()["type"] == "hello"
        ws.send_text(json.dumps({"type": "subscribe", "channels": chans, "rate_hz": 30}))
        client.post("/api/run", json={"rate": "1"})     # a chunk per 0.1 s: every chunk is sent
        deadline = time.monotonic() + 30
        while (not frames or frames[-1]["time_s"] < 2.5) and time.monotonic() < deadline:
            m = ws.receive_json()
            if m["type"] == "frame":
                frames.append(m)
        freeze = client.post("/api/freeze").json()
    client.post("/api/reset", json={})
    assert len(frames) >= 15
    tel = read(freeze["recording"] + "/telemetry.parquet")
    dt = 1.0 / engine.scn.run.base_rate_hz
    matched = 0
    for m in frames:
        v = m["values"]
        assert set(v) == set(chans)
        assert v["time_s"] == pytest.approx(v["frame"] * dt, abs=1e-9) == pytest.approx(m["time_s"], abs=1e-12)
        k = np.nonzero(tel["frame"] == v["frame"])[0]
        if k.size:     # a recorded frame: every value of the message is that record's
            matched += 1
            for c in chans:
                assert v[c] == tel[c][k[0]]
    assert [m["seq"] for m in frames] == sorted({m["seq"] for m in frames})
    assert matched >= 2                  # the records at 1 s and 2 s at least


_HOSTILE = [
    "not json", "{", "[]", "null", "42", '"subscribe"', '{"type": "subscribe"}',
    '{"type": "subscribe", "channels": "time_s"}', '{"type": "subscribe", "channels": ["no.such.channel"]}',
    '{"type": "subscribe", "channels": ["time_s"], "rate_hz": 1000}', '{"type": "crew", "throttle": "full"}',
    '{"type": "crew", "throttle": 5}', '{"type": "crew", "throttle": NaN}', '{"type": "crew", "aca": [1, 2]}',
    '{"type": "crew", "aca": [0, 0, 9]}', '{"type": "crew", "rod_click": 7}', '{"type": "launch"}',
    '{"type": "crew", "__class__": 1}', '{"type": "crew", "abort_stage": "yes please"}',
    '{"type": "subscribe", "channels": ["' + "a" * 300 + '"]}', "[" * 1500 + "]" * 1500,
    "x" * 100_000, '{"type": "ping", "extra": 1}', '{"type": "crew", "redesignate": "up"}',
    '{"type": "crew", "rod_click": 1}',      # valid, but the scenario has no LGC: refused
]


def test_thousand_hostile_messages_each_get_an_error_and_the_server_serves(engine):
    app = create_app(engine, ws_rate_per_s=1e6, ws_burst=1e6)
    with TestClient(app) as c:
        with c.websocket_connect("/ws") as ws:
            assert ws.receive_json()["type"] == "hello"
            kinds = set()
            for i in range(1000):
                msg = _HOSTILE[i % len(_HOSTILE)]
                if i % 97 == 5:
                    ws.send_bytes(b"\x00\xff\xfe binary")
                else:
                    ws.send_text(msg)
                while True:
                    m = ws.receive_json()
                    if m["type"] == "error":
                        kinds.add(m["error"].split(":")[0])
                        break
                    assert m["type"] == "event", m       # nothing else may come back
            assert len(kinds) >= 5                         # told what was wrong, not one blanket reply
            ws.send_text('{"type": "ping"}')
            assert ws.receive_json()["type"] == "pong"
            ws.send_text('{"type": "subscribe", "channels": ["time_s"], "rate_hz": 5}')
            assert ws.receive_json()["type"] == "subscribed"
        assert c.get("/api/status").status_code == 200


def test_websocket_rate_limit(engine):
    with TestClient(create_app(engine, ws_rate_per_s=0.1, ws_burst=3)) as c, c.websocket_connect("/ws") as ws:
        ws.receive_json()
        replies = []
        for _ in range(6):
            ws.send_text('{"type": "ping"}')
            replies.append(ws.receive_json()["type"])
        assert replies == ["pong"] * 3 + ["error"] * 3


def test_malformed_http_requests_are_refused_and_the_server_serves(engine):
    with TestClient(create_app(engine, command_rate_per_s=1e6, command_burst=1e6)) as c:
        bad = [
            ("/api/run", b"{", 422), ("/api/run", b'{"rate": 3}', 422), ("/api/run", b'{"rate": "100"}', 422),
            ("/api/run", b'{"rate": "1", "os": "system"}', 422), ("/api/reset", b'{"scenario": "../../etc/passwd"}', 422),
            ("/api/reset", b'{"scenario": "no-such"}', 409), ("/api/restore", b'{"name": "never saved"}', 409),
            ("/api/restore", b"{}", 422), ("/api/malfunctions", b'{"action": "explode", "name": "x"}', 422),
            ("/api/malfunctions", b'{"action": "insert", "name": "no.such"}', 409),
            ("/api/malfunctions", b'{"action": "insert", "name": "imu.psa.b303_800_pps", '
                                  b'"when": {"channel": "no.such", "op": "<", "value": 1}}', 409),
            ("/api/malfunctions", b'{"action": "insert", "name": "imu.psa.b303_800_pps", '
                                  b'"when": {"channel": "time_s", "op": "==", "value": 1}}', 422),
            ("/api/snapshot", b'{"name": "' + b"x" * 200 + b'"}', 422),
            ("/api/run", b'{"rate": "1", "pad": "' + b"x" * 20000 + b'"}', 413),
        ]
        for path, body, status in bad:
            r = c.post(path, content=body, headers={"Content-Type": "application/json"})
            assert r.status_code == status, (path, body[:60], r.status_code, r.text)
            assert "error" in r.json() and r.json()["error"]
        # streamed in chunks, with no content-length: the same 413 as a declared one (FastAPI's
        # body parser had turned the limit into a 400)
        chunks = [b'{"rate": "1", "pad": "'] + [b"x" * 4096] * 10 + [b'"}']
        r = c.post("/api/run", content=iter(chunks), headers={"Content-Type": "application/json"})
        assert r.status_code == 413 and "over" in r.json()["error"], (r.status_code, r.text)
        r = c.post("/api/run", content=iter([b'{"rate": ', b'"max"}']), headers={"Content-Type": "application/json"})
        assert r.status_code == 200, r.text                      # a small streamed body goes through
        assert c.post("/api/freeze").status_code == 200
        s = c.get("/api/status")
        assert s.status_code == 200 and s.json()["mode"] in ("init", "freeze")
    with TestClient(create_app(engine, command_rate_per_s=0.01, command_burst=2)) as c:
        codes = [c.post("/api/freeze").status_code for _ in range(4)]
        assert codes == [200, 200, 429, 429]
        assert c.get("/api/status").status_code == 200     # reads are not rate-limited


def test_token_required_when_set_and_remote_needs_a_flag(engine):
    with TestClient(create_app(engine, token="s3cret")) as c:
        assert c.get("/api/status").status_code == 401
        assert c.get("/api/status", headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert c.get("/api/status", headers={"Authorization": "Bearer s3cret"}).status_code == 200
        assert c.get("/api/status?token=s3cret").status_code == 200
        from starlette.websockets import WebSocketDisconnect

        with pytest.raises(WebSocketDisconnect):
            with c.websocket_connect("/ws") as ws:
                ws.receive_json()
        with c.websocket_connect("/ws?token=s3cret") as ws:
            assert ws.receive_json()["type"] == "hello"
    with pytest.raises(CommandError, match="allow-remote"):
        serve(SCENARIO, host="0.0.0.0")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_real_uvicorn_on_loopback(engine):
    import httpx
    import uvicorn
    from websockets.sync.client import connect

    port = _free_port()
    server = uvicorn.Server(uvicorn.Config(create_app(engine), host="127.0.0.1", port=port, log_level="warning",
                                           ws_max_size=1 << 20))
    th = threading.Thread(target=server.run, daemon=True)
    th.start()
    try:
        deadline = time.monotonic() + 20
        while not server.started:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        base = f"http://127.0.0.1:{port}"
        assert httpx.post(base + "/api/reset", json={}).status_code == 200
        for page in ("/instructor", "/crew", "/static/crew.js", "/static/instructor.js", "/static/station.js"):
            r = httpx.get(base + page)
            assert r.status_code == 200 and len(r.text) > 500, page
        with connect(f"ws://127.0.0.1:{port}/ws") as ws:
            assert json.loads(ws.recv())["type"] == "hello"
            ws.send(json.dumps({"type": "subscribe", "channels": ["time_s", "frame"], "rate_hz": 20}))
            assert httpx.post(base + "/api/run", json={"rate": "10"}).status_code == 200
            times = []
            while len(times) < 5:
                m = json.loads(ws.recv(timeout=20))
                if m["type"] == "frame":
                    times.append(m["time_s"])
            ws.send("x" * 10_000)                           # oversized for the app: an error reply
            while (m := json.loads(ws.recv(timeout=20)))["type"] != "error":
                pass
            assert "bytes" in m["error"]
        assert httpx.post(base + "/api/freeze").json()["mode"] == "freeze"
        assert times == sorted(times) and times[-1] > times[0]
        assert httpx.get(base + "/api/status").json()["mode"] == "freeze"
    finally:
        server.should_exit = True
        th.join(10)


def test_cli_serve_refuses_bad_arguments_before_building():
    from typer.testing import CliRunner

    from lemsim.cli import app

    r = CliRunner().invoke(app, ["serve", "no-such-scenario"])
    assert r.exit_code == 2 and "no station scenario" in r.output
    r = CliRunner().invoke(app, ["serve", SCENARIO, "--rate", "7"])
    assert r.exit_code == 2 and "--rate" in r.output
    t = time.monotonic()
    r = CliRunner().invoke(app, ["serve", SCENARIO, "--host", "0.0.0.0"])
    assert r.exit_code == 2 and "--allow-remote" in r.output
    assert time.monotonic() - t < 5.0                    # refused before anything was built


def test_pacing_sixty_seconds_at_x1_keeps_sim_time_within_one_percent(engine):
    """60 s of wall time at ×1: the simulated time run is within 1 % of it (the frame-time
    figures go to benchmarks/bench_station.py, not to an assertion)."""
    engine.call("reset")
    engine.call("rate", "1")
    try:
        w0 = time.perf_counter()
        engine.call("run")
        time.sleep(60.0)
        st = engine.call("freeze")
        wall = time.perf_counter() - w0
    finally:
        engine.call("rate", "max")
        engine.call("reset")
    assert abs(st["sim_time_s"] - wall) / wall < 0.01, (st["sim_time_s"], wall, st["late_chunks"], st["resyncs"])


def test_direct_hand_controllers_fire_the_jets_that_turn_and_push_that_way():
    """propulsion.rcs_direct_requests (the hand controllers without the LGC): checked against
    the jets' torque and force computed here with numpy from their positions and directions."""
    import jax.numpy as jnp

    from lemsim.vehicle.propulsion import PropulsionParams, rcs_direct_requests

    pp = PropulsionParams.default()
    pos = np.asarray(pp.rcs_jet_position_m)
    d = np.asarray(pp.rcs_jet_direction)
    torque = np.cross(pos - pos.mean(axis=0), d)
    dt = 0.05
    for axis in range(3):
        for sign in (1.0, -1.0):
            defl = np.zeros(3)
            defl[axis] = 0.6 * sign
            req = np.asarray(rcs_direct_requests(pp, jnp.asarray(defl), jnp.zeros(3), dt))
            on = req > 0
            assert on.sum() >= 2 and np.allclose(req[on], 0.6 * dt)
            # the fired jets' torque turns the LEM the way the stick is deflected, about that axis
            net = torque[on].sum(axis=0)
            assert net[axis] * sign > 0 and abs(net[axis]) > 2 * np.abs(np.delete(net, axis)).max()
            trans = np.zeros(3)
            trans[axis] = sign
            req = np.asarray(rcs_direct_requests(pp, jnp.zeros(3), jnp.asarray(trans), dt))
            on = req > 0
            force = d[on].sum(axis=0)
            assert np.allclose(req[on], dt) and force[axis] * sign >= 1.9
            assert np.abs(np.delete(force, axis)).max() < 1e-9
    # the dead band: a stick barely out of detent fires nothing
    assert float(jnp.max(rcs_direct_requests(pp, jnp.array([0.04, -0.04, 0.0]), jnp.zeros(3), dt))) == 0.0


def test_removing_one_of_two_malfunctions_sharing_a_leaf_keeps_the_other(client, engine):
    """The inner CDU's cos loss and its read-counter failure share the fail flag B52 (and the
    offset): removing the read-counter failure leaves the cos loss in force — B52 1 and the
    offset π in the params the next frames fly (restoring every leaf of the removed entry
    cleared B52 while the station still listed the cos loss as active)."""
    _reset(client)
    for name in ("cdu-inner-cos-loss", "cdu-inner-read-counter"):
        assert client.post("/api/malfunctions", json={"action": "insert", "name": name}).status_code == 200
    r = client.post("/api/malfunctions", json={"action": "remove", "name": "cdu-inner-read-counter"})
    assert r.status_code == 200 and r.json()["active"] == ["cdu-inner-cos-loss"]
    cdu = engine.params.imu.cdu
    assert float(cdu.b52_ig_cdu_fail) == 1.0 and float(cdu.disturbance_offset_rad[0]) == pytest.approx(np.pi)
    client.post("/api/malfunctions", json={"action": "remove", "name": "cdu-inner-cos-loss"})
    nominal = engine.built.params.imu.cdu
    assert float(engine.params.imu.cdu.b52_ig_cdu_fail) == float(nominal.b52_ig_cdu_fail) == 0.0
    assert float(engine.params.imu.cdu.disturbance_offset_rad[0]) == float(nominal.disturbance_offset_rad[0])


def test_snapshots_whose_names_sanitise_alike_get_their_own_files(client, engine):
    """"a b" and "a_b" (and "t[1]", "t_1_") are different snapshots: each its own .lemsnap,
    so restoring the first never flies from the second's file."""
    _reset(client)
    _run_until(client, 1.0)
    files = {}
    for name in ("a b", "a_b", "t[1]", "t_1_"):
        r = client.post("/api/snapshot", json={"name": name})
        assert r.status_code == 200, r.text
        files[name] = r.json()["file"]
    assert len(set(files.values())) == 4, files
    assert files["a_b"].endswith("-a_b.lemsnap")          # a name that needs no change keeps it


def test_a_segment_after_a_missions_time_skip_schedules_its_rows_on_the_missions_clock(tmp_path, engine):
    """After a mission's surface stay is skipped the clock is frame · dt + offset: an action the
    station logged there becomes a row at that time (half a frame early, so it fires in its
    frame), not at frame · dt hours before."""
    from lemsim.sim.provenance import scenario_toml

    (tmp_path / "scenario.toml").write_text(scenario_toml(engine.scn))
    dt = 1.0 / engine.scn.run.base_rate_hz
    lines = [{"header": {"scenario": engine.scn.name, "frames_per_chunk": 10, "start": "reset"}},
             {"frame": 200, "params": {"imu.gyro.fixed_drift_meru[1]": 100.0}, "label": "before"},
             {"frame": 400, "offset_s": 77_000.0, "params": {"imu.gyro.fixed_drift_meru[1]": 0.0}, "label": "after"}]
    (tmp_path / "inputs.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    rows = {e.label: e for e in timeline_scenario(tmp_path).events}
    assert rows["before"].at_s == 200 * dt
    assert rows["after"].at_s == pytest.approx(399.5 * dt + 77_000.0, abs=1e-9)
