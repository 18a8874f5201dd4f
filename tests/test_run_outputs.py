"""The outputs of a run can be trusted: strict JSON summaries of every built-in scenario, only
meaningful fields, provenance, a resolved scenario.toml, interrupted and non-finite runs that
keep what was simulated and say so, and one run per folder."""

import copy
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from importlib import resources
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pyarrow.parquet as pq
import pytest

import lemsim
from lemsim.api import run_scenario
from lemsim.pytree import replace
from lemsim.sim import scenario, sequencer
from lemsim.sim.provenance import to_toml
from lemsim.sim.recorder import read, read_metadata
from lemsim.sim.run import NonFiniteError, STEP_ORDER
from lemsim.units import FT

#: shortened durations (s) so the suite stays quick; the descent and alignments run to their end
#: (the ascents only past lift-off: their flights are checked in tests/test_ascent_closed_loop.py)
SHORT = {"coast": 120.0, "doi": 130.0, "doi-lgc": 130.0, "surface": 20.0, "mission": 20.0,
         "ascent": 20.0, "ascent-intercept": 40.0, "abort-stage": 20.0,
         "rendezvous": 120.0, "rendezvous-tpi": 120.0}


def _strict(text: str):
    def no_constant(name):
        raise ValueError(f"non-JSON constant {name}")
    return json.loads(text, parse_constant=no_constant)


@pytest.fixture(scope="module")
def builtin_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("builtins")
    out = {}
    for name in scenario.builtin_names():
        data = tomllib.loads((resources.files("lemsim") / "scenarios" / f"{name}.toml").read_text())
        if name in SHORT:
            data["run"]["duration_s"] = SHORT[name]
        f = tmp / f"{name}.toml"
        f.write_text(to_toml(data))
        out[name] = run_scenario(f, out_dir=tmp / "runs", write_report=name in ("descent", "doi-lgc", "coast"))
    return out


def test_every_builtin_summary_is_strict_json(builtin_runs):
    assert set(builtin_runs) == set(scenario.builtin_names())
    for name, r in builtin_runs.items():
        s = _strict((r.out_dir / "summary.json").read_text())
        assert s["scenario"] == name and s["records"] == len(read(r.out_dir / "telemetry.parquet")["time_s"])
    # the DOI run has no powered descent: its pdi time would be NaN; it is absent, not NaN
    assert "pdi_time_s" not in _strict((builtin_runs["doi-lgc"].out_dir / "summary.json").read_text())


def test_every_builtin_descent_lands_within_the_gear_limits_near_its_site(builtin_runs):
    """The built-in powered descents flown to their end — the seed's law over the sphere and over
    the synthetic relief, and the flown law — touch down within the gear's design limits (NASA
    TN D-6850) and 200 m of the targeted site. `descent-profile` crashed 4 km short at +566 s with
    the seed's legible 15,000-ft mixing start (its scenario file says why); its landing radar must
    read the relief: the terrain under the LEM varies by more than 40 m along the track."""
    from lemsim.analysis.summary import GEAR_LIMITS

    for name in ("descent", "descent-flown", "descent-profile"):
        s = builtin_runs[name].summary
        assert s["end_reason"] == "touchdown", (name, s["end_reason"])
        for k, lim in GEAR_LIMITS.items():
            assert abs(s[k]) <= lim, (name, k, s[k])
        assert s["miss_m"] <= 200.0, (name, s["miss_m"])
    tel = read(builtin_runs["descent-profile"].out_dir / "telemetry.parquet")
    r = np.stack([tel[f"true.position_{a}_m"] for a in "xyz"], -1)
    relief = np.linalg.norm(r, axis=-1) - tel["true.altitude_m"]       # terrain radius under the LEM (+ CG)
    assert np.ptp(relief[tel["true.landed"] < 0.5]) > 40.0


def test_summary_fields_mean_something_for_the_run(builtin_runs):
    d = builtin_runs["descent"].summary
    assert d["end_reason"] == "touchdown" and "miss_m" in d and isinstance(d["lgc_final_phase"], int)
    assert "periapsis_altitude_m" not in d and "eccentricity" not in d       # landed: no orbit
    c = builtin_runs["coast"].summary
    assert "touchdown_time_s" not in c and "pdi_time_s" not in c and "periapsis_altitude_m" in c
    # the 60 x 9 nmi orbit of the coast scenario, from the summary's own apsides (osculating
    # two-body elements; the truth flies J2/C22, whose short-period terms move the osculating
    # apsides by up to about (3/2) J2 R ≈ 530 m)
    tol = 1.5 * 2.0322e-4 * 1_738_000.0
    assert c["periapsis_altitude_m"] == pytest.approx(9.0 * 1852.0, abs=tol)
    assert c["apoapsis_altitude_m"] == pytest.approx(60.0 * 1852.0, abs=tol)
    for k in ("pdi_time_s", "lgc_final_phase", "miss_m", "touchdown_time_s"):
        assert k not in builtin_runs["doi-lgc"].summary, k
    s = builtin_runs["surface"].summary                     # landed throughout: no altitudes, no orbit
    assert s["landed"] and "min_altitude_m" not in s and "eccentricity" not in s


def test_rendezvous_summary_holds_the_issue_12_fields(builtin_runs):
    """summary.json of a rendezvous run: the final range and range rate, the rendezvous ΔV, the
    corrections (time and Δv each) and the propellant left, against the run's telemetry."""
    r = builtin_runs["rendezvous"]
    s = _strict((r.out_dir / "summary.json").read_text())
    tel = read(r.out_dir / "telemetry.parquet")
    assert math.isclose(s["final_range_m"], float(tel["csm.range_m"][-1]), rel_tol=1e-9)
    assert math.isclose(s["final_range_rate_mps"], float(tel["rdv.range_rate_mps"][-1]), rel_tol=1e-9, abs_tol=1e-12)
    assert math.isclose(s["rendezvous_delta_v_mps"], float(tel["rdv.burn_delta_v_mps"][-1]), abs_tol=1e-12)
    assert math.isclose(s["rcs_propellant_left_kg"], float(tel["rcs.propellant_kg"][-1]), rel_tol=1e-12)
    assert math.isclose(s["aps_propellant_left_kg"], float(tel["aps.propellant_kg"][-1]), rel_tol=1e-12)
    assert isinstance(s["corrections"], list) and len(s["corrections"]) == int(tel["rdv.burns"][-1])
    assert all({"time_s", "delta_v_mps"} <= set(c) for c in s["corrections"])


def test_lgc_altitude_is_valid_in_the_first_record(builtin_runs):
    tel = builtin_runs["descent"].telemetry
    h_true, h_lgc = tel["true.altitude_m"][0], tel["lgc.altitude_m"][0]
    # the descent starts at the 50,000 ft perilune; the LGC's altitude is its state vector's,
    # loaded with the scenario's radial error (not 0, which drew a vertical line on every plot)
    lgc = builtin_runs["descent"].built.scenario.lgc
    assert h_true == pytest.approx(50_000 * FT, abs=30.0)
    err = lgc.state_vector_error.radial_m + lgc.initial_altitude_error_m
    assert h_lgc == pytest.approx(h_true + err, abs=30.0)
    hdot = tel["lgc.altitude_rate_mps"][0]
    assert abs(hdot) < 5.0 and hdot == pytest.approx(tel["true.altitude_rate_mps"][0], abs=1.0)


def test_run_folder_holds_provenance_and_the_resolved_scenario(builtin_runs):
    r = builtin_runs["descent"]
    meta = read_metadata(r.out_dir / "telemetry.parquet")
    assert meta["lemsim.scenario"] == "descent" and meta["lemsim.epoch_utc"] == "1969-07-20T20:05:05"
    assert float(meta["lemsim.record_rate_hz"]) == 1.0 and meta["lemsim.seed"] == "0"
    assert meta["lemsim.version"] == "0.1.0"
    if (Path(lemsim.__file__).parents[2] / ".git").exists():
        assert len(meta["lemsim.git_commit"].split("-")[0]) == 40
    again = scenario.load(r.out_dir / "scenario.toml")
    assert again == r.built.scenario


def test_report_descent_figure_first_and_files_listed(builtin_runs):
    r = builtin_runs["descent"]
    names = [f.name for f in r.files]
    assert names == sorted(["descent.png", "ground_track.png", "report.html", "scenario.toml", "summary.json",
                            "telemetry.parquet", "timeline.png", "window_view.png"])
    page = (r.out_dir / "report.html").read_text()
    assert page.index("descent.png") < page.index("timeline.png")
    assert "<td>m/s</td>" in page and "-0.000" not in page
    assert "descent.png" not in [f.name for f in builtin_runs["doi-lgc"].files]


def test_figures_drawn_in_a_child_equal_those_drawn_here(builtin_runs, tmp_path, monkeypatch):
    """The descent figure drawn in a forked child (report.in_child) is the same file, byte for
    byte, in the same place of the list, as the one drawn in this process."""
    from lemsim.analysis import report

    r = builtin_runs["descent"]
    forked = report.figures(r.telemetry, tmp_path / "forked", r.summary)
    monkeypatch.setenv("LEMSIM_DRAW_PROCESSES", "1")
    assert not report.parallel_drawing()
    here = report.figures(r.telemetry, tmp_path / "here", r.summary)
    assert [p.name for p in forked] == [p.name for p in here] and forked[0].name == "descent.png"
    for a, b in zip(forked, here):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_a_figure_the_child_cannot_draw_is_drawn_here_and_its_error_raised_here(tmp_path):
    from lemsim.analysis import report

    if not report.parallel_drawing():
        pytest.skip("no fork or one CPU: in_child draws at once")
    parent = os.getpid()

    def by_whom(path):
        def draw():
            path.write_text(str(os.getpid()))
            return path
        return draw

    p = tmp_path / "a.txt"
    wait = report.in_child(by_whom(p), p)
    assert wait() == p and int(p.read_text()) != parent            # drawn by another process

    def only_here():
        if os.getpid() != parent:
            raise RuntimeError("fails in the child")
        return by_whom(tmp_path / "b.txt")()

    q = tmp_path / "b.txt"
    assert report.in_child(only_here, q)() == q and int(q.read_text()) == parent

    def always_fails():
        raise ValueError("no such channel")

    wait = report.in_child(always_fails, tmp_path / "c.txt")
    with pytest.raises(ValueError, match="no such channel"):
        wait()


def test_milestones_are_apollo11s_and_angles_unwrap():
    from lemsim.analysis.report import APOLLO11_MILESTONES, series

    table = {name: (t, h, hd) for name, t, h, hd in APOLLO11_MILESTONES}
    # REFERENCES.md, powered descent: high gate +507 s at 7,129 ft, -125 ft/s; low gate +617 s, 410 ft
    assert table["high gate"] == (507.0, 7_129.0, -125.0) and table["low gate"][:2] == (617.0, 410.0)
    roll = np.array([170.0, 179.0, -179.0, -170.0])           # through ±180°
    assert np.allclose(series({"true.roll_deg": roll}, "true.roll_deg"), [170.0, 179.0, 181.0, 190.0])


def test_summary_formatting_and_units():
    from lemsim.analysis.summary import format_value, to_json, unit_of

    assert format_value(-0.0001) == "0.000" and format_value(-0.0) == "0.000"
    assert format_value(1234) == "1,234" and format_value(-1.5) == "-1.500"
    assert unit_of("touchdown_vertical_speed_mps") == "m/s" and unit_of("miss_m") == "m"
    assert unit_of("dps_propellant_left_kg") == "kg" and unit_of("records") == ""
    assert _strict(to_json({"a": float("nan"), "b": np.float64(np.inf), "c": np.int64(3)})) == \
        {"a": None, "b": None, "c": 3}


# --- non-finite runs ----------------------------------------------------------------------------

COAST = """name = "short"
epoch_utc = "1969-07-20T19:10:00"
[run]
duration_s = {duration}
base_rate_hz = {base}
record_rate_hz = 1.0
chunk_records = 50
[initial.orbit]
periapsis_altitude_nmi = 9.0
apoapsis_altitude_nmi = 60.0
inclination_deg = 178.75
[initial.attitude]
pitch_deg = 90.0
roll_deg = 180.0
"""


def test_a_non_finite_run_keeps_the_good_records_and_names_the_first_subsystem(tmp_path):
    """A DPS burn with a NaN throttle from t = 5.5 s: the DPS goes bad first; everything after
    it in the step (true motion, IMU, …) follows in the same frame."""
    f = tmp_path / "nan.toml"
    f.write_text(COAST.format(duration=60.0, base=20.0))

    def nan_burn(b):
        seq = replace(b.params.sequencer, start_s=jnp.array([5.5]), max_duration_s=jnp.array([10.0]),
                      throttle=jnp.array([np.nan]), engine=jnp.array([float(sequencer.ENGINE_DPS)]),
                      cutoff_dv_mps=jnp.array([np.inf]))
        return dataclasses.replace(b, params=replace(b.params, sequencer=seq),
                                   state=replace(b.state, sequencer=sequencer.initial_state(seq)))

    with pytest.raises(NonFiniteError) as info:
        run_scenario(f, out_dir=tmp_path / "runs", overrides=nan_burn, write_report=False)
    err = info.value
    assert err.subsystem == "dps" and "first in subsystem dps" in str(err)
    assert STEP_ORDER.index("dps") < STEP_ORDER.index("true") < STEP_ORDER.index("imu")
    assert err.frame == 111 and err.time_s == pytest.approx(5.55)      # the first frame of the burn
    tel = read(tmp_path / "runs" / "short" / "telemetry.parquet")
    assert np.array_equal(tel["time_s"], np.arange(6.0))              # records 0..5 s kept, all finite
    assert all(np.all(np.isfinite(v)) for v in tel.values())
    s = _strict((tmp_path / "runs" / "short" / "summary.json").read_text())
    assert s["end_reason"] == "non-finite" and "dps" in s["non_finite"] and s["records"] == 6


# --- interrupted runs (subprocess) --------------------------------------------------------------

def _interrupt(tmp_path, signum):
    f = tmp_path / "long.toml"
    f.write_text(COAST.format(duration=20 * 86400.0, base=1.0))      # would take many minutes
    out = tmp_path / "runs"
    old = out / "short"
    old.mkdir(parents=True)
    for stale in ("summary.json", "descent.png", "timeline.png", "report.html"):   # an earlier run
        (old / stale).write_text("old run")
    env = dict(os.environ, PYTHONPATH=str(Path(lemsim.__file__).parents[1]), COLUMNS="100")
    proc = subprocess.Popen([sys.executable, "-m", "lemsim.cli", "run", str(f), "--out", str(out)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    partial = out / ".short.partial" / "telemetry.parquet.partial"
    deadline = time.time() + 300
    while not (partial.exists() and partial.stat().st_size > 0) and time.time() < deadline:
        if proc.poll() is not None:
            break
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signum)
    try:
        printed, _ = proc.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    return proc.returncode, printed, old


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_an_interrupted_run_finishes_its_outputs_and_says_so(tmp_path, signum):
    code, printed, folder = _interrupt(tmp_path, signum)
    assert code == 128 + signum, printed
    assert "interrupted" in printed and "Traceback" not in printed
    s = _strict((folder / "summary.json").read_text())
    assert s["end_reason"] == "interrupted" and s["interrupted_by"] == signal.Signals(signum).name
    table = pq.read_table(folder / "telemetry.parquet")        # footer written: readable
    t = table.column("time_s").to_numpy()
    assert s["records"] == len(t) >= 1 and s["end_time_s"] == t[-1] < 20 * 86400.0
    assert np.all(np.diff(t) == 1.0)
    # one run per folder: the earlier run's descent figure is gone, the new figures are there
    assert not (folder / "descent.png").exists()
    assert (folder / "timeline.png").read_bytes()[:4] == b"\x89PNG"
    assert (folder / "scenario.toml").exists()
    assert not list(folder.parent.glob(".*partial*"))


def test_a_rerun_replaces_the_earlier_outputs(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(COAST.format(duration=5.0, base=20.0))
    (tmp_path / "runs" / "short").mkdir(parents=True)
    (tmp_path / "runs" / "short" / "alignment.png").write_text("old")
    (tmp_path / "runs" / "short" / "notes.txt").write_text("mine")
    r = run_scenario(f, out_dir=tmp_path / "runs", write_report=False)
    left = sorted(p.name for p in r.out_dir.iterdir())
    assert left == ["notes.txt", "scenario.toml", "summary.json", "telemetry.parquet"]
    assert math.isclose(r.summary["end_time_s"], 5.0)


def test_a_non_finite_initial_record_is_caught_at_t0(tmp_path):
    f = tmp_path / "nan0.toml"
    f.write_text(COAST.format(duration=10.0, base=20.0))

    def nan_mass(b):            # the DPS propellant load NaN: the t = 0 record is already bad
        lem = replace(b.state.lem, dps_propellant_kg=jnp.asarray(np.nan))
        return dataclasses.replace(b, state=replace(b.state, lem=lem))

    with pytest.raises(NonFiniteError) as info:
        run_scenario(f, out_dir=tmp_path / "runs", overrides=nan_mass, write_report=False)
    assert info.value.frame == 0 and info.value.subsystem == "dps"
    s = _strict((tmp_path / "runs" / "short" / "summary.json").read_text())
    assert s["end_reason"] == "non-finite" and s["records"] == 1 and s["dps_propellant_left_kg"] is None


_NAN0_COLD = """
import dataclasses, sys
import numpy as np, jax.numpy as jnp
from lemsim.api import run_scenario
from lemsim.pytree import replace
from lemsim.sim.run import NonFiniteError
def nan_mass(b):
    lem = replace(b.state.lem, dps_propellant_kg=jnp.asarray(np.nan))
    return dataclasses.replace(b, state=replace(b.state, lem=lem))
try:
    run_scenario(sys.argv[1], out_dir=sys.argv[2], overrides=nan_mass, write_report=False)
except NonFiniteError as exc:
    sys.exit(3 if exc.frame == 0 else 4)
"""


def test_a_run_ended_at_t0_waits_for_its_chunks_compile_and_exits_cleanly(tmp_path):
    """With the disk cache on, the chunk compiles in a thread beside the t = 0 record
    (jitcache.CachedFunction.start); when the run ends at t = 0 the process must still wait for
    it at exit: one that exits while XLA compiles in another thread aborts (SIGABRT)."""
    f = tmp_path / "nan0.toml"
    f.write_text(COAST.format(duration=10.0, base=20.0))
    env = {**os.environ, "LEMSIM_JIT_CACHE": str(tmp_path / "jit"), "LEMSIM_JAX_CACHE": str(tmp_path / "jax")}
    done = subprocess.run([sys.executable, "-c", _NAN0_COLD, str(f), str(tmp_path / "runs")], env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 3, (done.returncode, done.stderr[-2000:])
    assert "terminate called" not in done.stderr


def test_an_alignment_procedure_stops_on_request():
    """The stop flag ends an alignment before its first window: nothing is simulated after t = 0."""
    from lemsim.sim.procedures import run_alignment

    built = scenario.build(scenario.load("align-orbit"))
    res = run_alignment(built, stop=lambda: True)
    assert res.reason == "interrupted" and len(res.telemetry["time_s"]) == 1
