"""The instructor station's engine on a mission's time skip (``sim/mission.py``): the surface
stay skipped in one frame is logged as an event, the station's clock is the simulation's
(telemetry ``time_s``, the skipped time included) while pacing and the scenario's end time count
flown frames, and a touchdown ends the run only when the scenario's ``run.stop_on_touchdown``
says so (a mission flies on after the landing).

One compiled engine for the module, on the landed skip scenario of ``test_mission.py`` (the skip
comes in its first frame).
"""

from __future__ import annotations

import dataclasses

import pytest

pytest.importorskip("fastapi")

from lemsim.sim import scenario  # noqa: E402
from lemsim.station.engine import Engine  # noqa: E402
from test_mission import SKIP_SCENARIO  # noqa: E402


@pytest.fixture(scope="module")
def engine():
    e = Engine(scenario.parse(SKIP_SCENARIO), out_dir=None, rate="max").start()
    yield e
    e.stop()


def _frames(e, n: int) -> list[tuple]:
    """Run ``n`` frames on the engine thread: (frame, station clock, telemetry time_s) after each."""
    def go():
        out = []
        for _ in range(n):
            e._chunk()
            out.append((e._frame, e.sim_time_s, e.flown_time_s, e.latest["values"]["time_s"]))
        return out
    return e.submit(go).result(600)


def test_the_skip_is_logged_and_the_clock_includes_it_while_flown_time_paces(engine):
    e = engine
    out = _frames(e, 10)
    skip = float(e.state.mission.skip_s)
    assert skip > 3600.0                                       # the stay: hours, not frames
    dt = e.dt_s
    for frame, clock, flown, tel_t in out:
        assert flown == pytest.approx(frame * dt, abs=1e-9)           # pacing / duration: flown frames
        assert clock == pytest.approx(tel_t, abs=1e-6)                 # the station shows the clock
        assert clock == pytest.approx(frame * dt + skip, abs=1e-6)
    ev = [x for x in e.events if x["kind"] == "time skip"]
    assert len(ev) == 1, e.events
    assert f"{skip:,.0f} s" in ev[0]["text"]
    assert ev[0]["sim_time_s"] == pytest.approx(round(dt + skip, 3), abs=1e-3)   # logged on the clock
    st = e.status()
    assert st["flown_time_s"] == pytest.approx(out[-1][2]) and st["sim_time_s"] == pytest.approx(out[-1][1])


def test_a_touchdown_freezes_only_when_the_scenario_stops_on_it(engine):
    e = engine
    assert e.built.config.stop_on_touchdown is False

    def go():
        # present the next frame as the first one landed (the engine decides on the previous
        # record), running; then freeze again so that the loop does not run on
        e.mode = "run"
        e.latest["values"]["true.landed"] = 0.0
        e._chunk()
        mode, e.mode = e.mode, "freeze"
        return mode

    assert e.submit(go).result(600) == "run"         # logged, not frozen: the mission flies on
    assert sum(x["kind"] == "touchdown" for x in e.events) == 1
    e.built = dataclasses.replace(e.built, config=dataclasses.replace(e.built.config, stop_on_touchdown=True))
    assert e.submit(go).result(600) == "freeze"
    assert sum(x["kind"] == "touchdown" for x in e.events) == 2
