"""Hostile and careless scenario files: each is refused with one message naming the field or
the file and what is allowed, never a traceback; a fuzz test of mutated built-in scenarios."""

import copy
import math
import tomllib
from importlib import resources

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from lemsim.cli import app
from lemsim.sim import scenario
from lemsim.sim.provenance import to_toml

BUILTIN = {n: tomllib.loads((resources.files("lemsim") / "scenarios" / f"{n}.toml").read_text())
           for n in scenario.builtin_names()}

SHORT = """name = "hostile"
epoch_utc = "1969-07-20T19:10:00"
[run]
duration_s = 10.0
[initial.orbit]
periapsis_altitude_nmi = 60.0
apoapsis_altitude_nmi = 60.0
"""


def _refused(data: dict) -> str:
    with pytest.raises(scenario.ScenarioError) as info:
        scenario.build(scenario.parse(data, "test"))
    return str(info.value)


def _cli_refuses(path, tmp_path, *needles):
    r = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp_path / "runs"), "--no-report"])
    out = r.output + (r.stderr if r.stderr_bytes is not None else "")
    assert r.exit_code == 2, out
    assert "Traceback" not in out
    assert r.exception is None or isinstance(r.exception, SystemExit)
    for n in needles:
        assert n in out, out
    return out


def _coast() -> dict:
    return copy.deepcopy(BUILTIN["coast"])


def _descent() -> dict:
    return copy.deepcopy(BUILTIN["descent"])


# --- files --------------------------------------------------------------------------------------

def test_a_file_that_is_not_utf8_is_refused_naming_the_file_and_line(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(SHORT.encode() + "description = \"Tranquillit\xe9\"\n".encode("latin-1"))
    with pytest.raises(scenario.ScenarioError, match=r"not UTF-8 text \(byte 0xe9 on line 8\)"):
        scenario.load(bad)
    _cli_refuses(bad, tmp_path, "latin1.toml", "UTF-8")


def test_a_directory_is_refused(tmp_path):
    with pytest.raises(scenario.ScenarioError, match="is a directory"):
        scenario.load(tmp_path)
    _cli_refuses(tmp_path, tmp_path, "is a directory")


def test_a_duplicated_key_is_named(tmp_path):
    f = tmp_path / "dup.toml"
    f.write_text(SHORT.replace("duration_s = 10.0", "duration_s = 10.0\nduration_s = 20.0"))
    with pytest.raises(scenario.ScenarioError, match=r"key 'duration_s' is given twice \(line 5"):
        scenario.load(f)


def test_a_builtin_name_never_leaves_the_package(tmp_path):
    outside = tmp_path / "evil.toml"
    outside.write_text(SHORT)
    rel = "../" * 12 + str(outside.with_suffix(""))[1:]
    with pytest.raises(scenario.ScenarioError) as info:
        scenario.load(rel)                        # a path without .toml: no such file, not a built-in
    assert "built-in" not in str(info.value)
    with pytest.raises(scenario.ScenarioError, match="no built-in scenario 'coastt'; did you mean 'coast'"):
        scenario.load("coastt")


@pytest.mark.parametrize("name", [".", "..", "../x", "-rf", ".hidden", "a/b"])
def test_names_must_be_plain(name):
    d = _coast()
    d["name"] = name
    assert "name" in _refused(d)


# --- field values -------------------------------------------------------------------------------

def test_a_subnormal_record_rate_is_refused_naming_the_field():
    d = _coast()
    d["run"]["record_rate_hz"] = 5e-324
    msg = _refused(d)
    assert "run.record_rate_hz" in msg and "greater than or equal to 0.0001" in msg


def test_a_seed_beyond_64_bits_is_refused_at_validation():
    d = _coast()
    d["run"]["seed"] = 2**63
    assert "run.seed" in _refused(d)
    d["run"]["seed"] = scenario.MAX_SEED                       # the largest allowed seed builds
    assert scenario.build(scenario.parse(d)).config.frames_per_record == 40


@pytest.mark.parametrize("field, value", [
    (("initial", "attitude", "rates_degps"), [float("nan"), 0.0, 0.0]),
    (("imu", "initial_misalignment_arcsec"), [0.0, float("inf"), 0.0]),
    (("run", "duration_s"), float("inf")),
    (("vehicle", "dps_propellant_kg"), float("nan")),
])
def test_non_finite_floats_are_refused(field, value):
    d = _coast()
    node = d
    for k in field[:-1]:
        node = node.setdefault(k, {})
    node[field[-1]] = value
    assert ".".join(field) in _refused(d)


def test_non_finite_state_vector_and_parameters_are_refused_from_toml(tmp_path):
    f = tmp_path / "nan.toml"
    f.write_text(SHORT.replace("[initial.orbit]\nperiapsis_altitude_nmi = 60.0\napoapsis_altitude_nmi = 60.0\n",
                               "[initial.state]\nposition_m = [nan, 0.0, 0.0]\nvelocity_mps = [0.0, 1600.0, 0.0]\n"))
    with pytest.raises(scenario.ScenarioError, match=r"initial\.state\.position_m\.0: .*finite"):
        scenario.load(f)
    g = tmp_path / "inf.toml"
    g.write_text(SHORT + '[imu.params]\n"gyro.fixed_drift_meru" = [inf, 0.0, 0.0]\n')
    with pytest.raises(scenario.ScenarioError, match=r"imu\.params\.gyro\.fixed_drift_meru: must be a finite"):
        scenario.load(g)


@pytest.mark.parametrize("section, table, path", [("lgc", "params", "lr.dropout_probability"),
                                                  ("lgc", "landing_radar_params", "dropout_probability"),
                                                  ("imu", "params", "gimbal_lock_warning_rad")])
def test_nan_parameters_that_were_silently_absorbed_are_refused(section, table, path):
    d = _descent()
    d.setdefault(section, {}).setdefault(table, {})[path] = float("nan")
    assert f"{section}.{table}.{path}" in _refused(d)


@pytest.mark.parametrize("field, value", [(("run", "duration_s"), True), (("run", "duration_s"), "1e3"),
                                          (("run", "chunk_records"), 2.5), (("run", "stop_on_touchdown"), 1),
                                          (("initial", "orbit", "inclination_deg"), "10")])
def test_types_are_strict(field, value):
    d = _coast()
    node = d
    for k in field[:-1]:
        node = node[k]
    node[field[-1]] = value
    assert ".".join(field) in _refused(d)


def test_a_parameter_path_through_a_leaf_is_refused():
    d = _coast()
    d["imu"] = {"params": {"amplifier_loss_rates_radps.sub": 1.0}}
    msg = _refused(d)
    assert "imu.params.amplifier_loss_rates_radps.sub" in msg and "not a group" in msg


def test_parameter_typos_get_did_you_mean():
    d = _coast()
    d["imu"] = {"params": {"gyro.fixed_drift_mer": [1.0, 0.0, 0.0]}}
    assert "did you mean 'gyro.fixed_drift_meru'" in _refused(d)
    d = _descent()
    d["lgc"]["params"] = {"lr.dropout_probabilty": 0.1}
    assert "did you mean 'lr.dropout_probability'" in _refused(d)
    d["lgc"]["params"] = {"lr.dropout_probability": [0.1, 0.2]}    # wrong shape
    assert "lgc.params.lr.dropout_probability: " in _refused(d) and "shape" in _refused(d)


def test_errors_while_building_name_the_section_and_reach_the_cli_as_exit_2(tmp_path):
    d = _descent()
    d["initial"]["descent_orbit"]["apolune_altitude_nmi"] = 5.0      # below the 50,000 ft perilune
    assert "initial.descent_orbit" in _refused(d)
    d = _coast()
    d["initial"] = {"state": {"position_m": [2.0e6, 0.0, 0.0], "velocity_mps": [100.0, 0.0, 0.0]}}
    assert "initial: " in _refused(d)                 # radial velocity: no local horizontal
    f = tmp_path / "typo.toml"
    f.write_text(SHORT + '[imu.params]\n"gyro.fixed_drift_mer" = [1.0, 0.0, 0.0]\n')
    _cli_refuses(f, tmp_path, "imu.params.gyro.fixed_drift_mer", "did you mean")


def test_an_output_folder_that_is_a_file_or_cannot_be_made_is_refused_before_the_run(tmp_path):
    f = tmp_path / "ok.toml"
    f.write_text(SHORT)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for out in (blocker, blocker / "sub"):
        r = CliRunner().invoke(app, ["run", str(f), "--out", str(out)])
        assert r.exit_code == 2 and "Traceback" not in r.output
        assert "output folder" in (r.output + r.stderr)
    assert list(tmp_path.rglob("*.parquet*")) == []


# --- fuzz ---------------------------------------------------------------------------------------

def _leaves(d, path=()):
    for k, v in d.items():
        if isinstance(v, dict):
            yield path + (k,), v
            yield from _leaves(v, path + (k,))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for i, x in enumerate(v):
                yield from _leaves(x, path + (k, i))
        else:
            yield path + (k,), v


def _set(d, path, value):
    node = d
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value


def _delete(d, path):
    node = d
    for k in path[:-1]:
        node = node[k]
    del node[path[-1]]


HOSTILE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-2**70, 2**70), st.booleans(),
    st.text(max_size=6), st.none(), st.lists(st.floats(allow_nan=True), max_size=4),
    st.lists(st.lists(st.integers(-3, 3), max_size=3), max_size=3), st.builds(dict), st.fixed_dictionaries({"x": st.just(1)}),
    st.sampled_from([0, -1, 1e-300, 5e-324, 1e308, -0.0, 2**63, "nan", "1969-13-45T99:00:00", [1, True, 2]]))

PARAM_PATHS = ["gyro.fixed_drift_meru", "accel.bias_mps2", "gimbal_lock_warning_rad", "lr.dropout_probability",
               "nav.site_radius_m", "amplifier_loss_rates_radps.sub", "gyro", "", ".", "gyro..x", "nope"]


@st.composite
def mutated(draw):
    name = draw(st.sampled_from(sorted(BUILTIN)))
    d = copy.deepcopy(BUILTIN[name])
    paths = [p for p, _ in _leaves(d)]
    touched = []
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["replace", "replace", "delete", "extra", "param"]))
        paths = [p for p, _ in _leaves(d)]
        if not paths:
            break
        p = draw(st.sampled_from(paths))
        try:
            if kind == "replace":
                _set(d, p, copy.deepcopy(draw(HOSTILE)))
            elif kind == "delete":
                _delete(d, p)
            elif kind == "extra":
                node = d
                for k in p[:-1]:
                    node = node[k]
                p = p[:-1] + (draw(st.sampled_from(["bogus", "seed", "name", "params", "Duration_s"])),)
                node[p[-1]] = copy.deepcopy(draw(HOSTILE))
            else:
                sec = draw(st.sampled_from(["imu", "lgc"]))
                node = d.setdefault(sec, {})
                if not isinstance(node, dict):
                    continue
                params = node.setdefault("params", {})
                if not isinstance(params, dict):
                    continue
                key = draw(st.sampled_from(PARAM_PATHS))
                params[key] = copy.deepcopy(draw(HOSTILE))
                p = (sec, "params", key)
        except (KeyError, TypeError, IndexError):
            continue
        touched.append(p)
    return name, d, touched


def _names_a_field(msg: str, touched) -> bool:
    """The message names one of the touched fields (or a section containing it)."""
    words = {str(k) for p in touched for k in p if str(k)} | {"name", "scenario"}
    return any(w in msg for w in words)


@settings(max_examples=2500, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(mutated())
def test_fuzz_mutated_builtins_are_accepted_or_refused_naming_a_field(case):
    name, data, touched = case
    try:
        scenario.parse(data, f"{name} (mutated)")
    except scenario.ScenarioError as exc:
        assert _names_a_field(str(exc), touched), (str(exc), touched)


NUDGE = st.sampled_from([0.0, 0.5, 0.9, 0.99, 1.01, 1.1, 1.5, 3.0, -1.0, 1e3])


@st.composite
def nudged(draw):
    """Valid-looking scenarios: a few numbers of a built-in scaled, so that many pass validation
    and reach build()."""
    name = draw(st.sampled_from(sorted(BUILTIN)))
    d = copy.deepcopy(BUILTIN[name])
    nums = [(p, v) for p, v in _leaves(d) if isinstance(v, float) and not isinstance(v, bool)]
    for _ in range(draw(st.integers(1, 2))):
        p, v = draw(st.sampled_from(nums))
        _set(d, p, v * draw(NUDGE))
    if draw(st.booleans()):
        d.setdefault("imu", {}).setdefault("params", {})[draw(st.sampled_from(PARAM_PATHS[:5]))] = \
            draw(st.sampled_from([0.0, 1.0, [0.0, 0.0, 0.0], [1e3, -1e3, 0.0], [[0.0]]]))
    return name, d


@settings(max_examples=40, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(nudged())
def test_fuzz_build_raises_only_scenario_errors(case):
    name, data = case
    try:
        built = scenario.build(scenario.parse(data, name))
    except scenario.ScenarioError as exc:
        assert str(exc).strip()
        return
    r = built.state.lem.position_m
    assert all(math.isfinite(float(x)) for x in r)


def test_resolved_toml_round_trips_every_builtin():
    """scenario.toml (the resolved scenario) loads back to the same validated scenario."""
    from lemsim.sim.provenance import scenario_toml

    for n in scenario.builtin_names():
        scn = scenario.load(n)
        again = scenario.parse(tomllib.loads(scenario_toml(scn)), n)
        assert again == scn
    assert tomllib.loads(to_toml({"a": {"b.c": [1.0, 2.0]}, "x": [{"y": 1}]})) == {"a": {"b.c": [1.0, 2.0]},
                                                                                    "x": [{"y": 1}]}


def test_parameters_doc_gives_every_imu_and_lgc_path_a_default_unit_and_meaning():
    from pathlib import Path

    from lemsim.lgc.computer import LgcParams
    from lemsim.pgns.imu import ImuParams
    from lemsim.pytree import leaf_paths
    from lemsim.sensors.landing_radar import LandingRadarParams

    text = (Path(__file__).resolve().parents[1] / "docs" / "parameters.md").read_text()
    imu_part = text.split("## IMU, PSA and CDU parameters")[1].split("## LGC parameters")[0]
    lgc_part = text.split("## LGC parameters")[1].split("## Landing-radar hardware")[0]
    lr_part = text.split("## Landing-radar hardware")[1].split("\n## ")[0]
    for part, params in ((imu_part, ImuParams.default()), (lgc_part, LgcParams.default()),
                         (lr_part, LandingRadarParams.default())):
        rows = [r.split("|")[1:5] for r in part.splitlines() if r.startswith("| `")]
        table = {p.strip().strip("`"): (d.strip(), u.strip(), m.strip()) for p, d, u, m in rows}
        assert list(table) == leaf_paths(params)
        for path, (default, unit, meaning) in table.items():
            assert default and meaning, path
            if path.endswith("_mps"):
                assert unit == "m/s", path
            if path.endswith("_rad"):
                assert unit == "rad", path
    assert table["dropout_probability"][0] == "0"


def test_an_alignment_that_cannot_start_is_refused_at_validation():
    d = copy.deepcopy(BUILTIN["align-surface"])
    d["initial"] = copy.deepcopy(BUILTIN["coast"]["initial"])
    assert "alignment.procedure = 'surface' needs the LEM landed" in _refused(d)


def test_a_builtin_name_wins_over_a_folder_of_that_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "coast").mkdir()                       # e.g. left by `lemsim run coast --out .`
    assert scenario.load("coast").name == "coast"
    with pytest.raises(scenario.ScenarioError, match="is a directory"):
        scenario.load("./coast")


TEXTS = {n: (resources.files("lemsim") / "scenarios" / f"{n}.toml").read_bytes() for n in scenario.builtin_names()}


@st.composite
def mangled_file(draw):
    """A built-in scenario file with a few bytes replaced, inserted or deleted."""
    name = draw(st.sampled_from(sorted(TEXTS)))
    b = bytearray(TEXTS[name])
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(b) - 1))
        op = draw(st.sampled_from(["set", "insert", "delete"]))
        byte = draw(st.sampled_from([b"=", b"[", b"]", b'"', b"\n", b"\xff", b"\xe9", b"0", b"-", b"nan", b"inf",
                                     b"true", b".", b",", b"#", b"\x00", b"{", b"}"]))
        if op == "set":
            b[i:i + 1] = byte
        elif op == "insert":
            b[i:i] = byte
        else:
            del b[i]
    return name, bytes(b)


@settings(max_examples=600, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(mangled_file())
def test_fuzz_mangled_files_load_or_are_refused(case):
    import tempfile
    from pathlib import Path

    name, raw = case
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / f"{name}.toml"
        f.write_bytes(raw)
        try:
            scenario.load(f)
        except scenario.ScenarioError as exc:
            assert str(exc).startswith(("scenario", "no built-in")), str(exc)


def test_a_scenario_refused_while_building_leaves_no_staging_folder(tmp_path):
    f = tmp_path / "typo.toml"
    f.write_text(SHORT + '[imu.params]\n"gyro.fixed_drift_mer" = [1.0, 0.0, 0.0]\n')
    _cli_refuses(f, tmp_path, "did you mean")
    assert not list((tmp_path / "runs").glob(".*"))


def test_builtin_scenarios_use_tables_not_inline_tables():
    """So that the README's `[imu.params]` example can be added to a copy of any built-in."""
    for n, raw in TEXTS.items():
        code = "\n".join(line.split("#", 1)[0] for line in raw.decode().splitlines())
        assert "= {" not in code, n


@pytest.mark.parametrize("params, field", [
    ({"n_corrections": 5.0}, "n_corrections"),              # a fifth correction has no slot: it fired at once
    ({"n_corrections": 1.5}, "n_corrections"),
    ({"correction_delays_s": [1700.0, 900.0, float("inf"), float("inf")]}, "correction_delays_s"),
    ({"gates_m": [3000.0, 8000.0, 1000.0]}, "gates_m"),
    ({"gates_m": [8000.0, float("inf"), 1000.0]}, "gates_m"),
    ({"gate_rates_mps": [-20.0, 10.0, 4.0]}, "gate_rates_mps"),   # read as 1 m/s: T_I 8,000 s away
])
def test_rendezvous_pad_loads_program_3_cannot_fly_are_refused_naming_the_field(params, field):
    d = copy.deepcopy(BUILTIN["rendezvous"])
    d["lgc"]["rendezvous_params"] = {**d["lgc"].get("rendezvous_params", {}), **params}
    msg = _refused(d)
    assert f"lgc.rendezvous_params.{field}" in msg, msg


@pytest.mark.parametrize("crew, needle", [
    ({"engine_stop": 2.0}, "engine_stop = 2: must be one of 0, 1"),     # 2: reverse thrust (1 − 2)
    ({"stage": 0.5}, "stage = 0.5: must be one of 0, 1"),              # half a descent stage left
    ({"ttca_y": 0.4}, "ttca_y = 0.4: must be one of -1, 0, 1"),
    ({"throttle": 1.5}, "throttle = 1.5: must be in [0, 1]"),
    ({"rod_clicks": 0.5}, "rod_clicks = 0.5: must be a whole number"),
])
def test_a_crew_input_out_of_its_values_is_refused_in_an_event_and_in_the_timeline(crew, needle):
    (name, value), = crew.items()
    msg = _refused(dict(_descent(), events=[{"at_s": 1.0, "crew": crew}]))
    assert "events.0.crew" in msg and needle in msg, msg
    msg = _refused(dict(_descent(), crew={"timeline": [{"t_s": 1.0, "input": name, "value": value}]}))
    assert "crew.timeline.0" in msg and needle in msg, msg


def test_the_lgcs_inputs_and_channels_are_refused_in_a_scenario_without_it():
    """Without an [lgc] a condition on an LGC, landing-radar or rendezvous channel read 0 and fired
    at once, and ABORT STAGE or the ROD switch were listed as fired while nothing read them."""
    msg = _refused(dict(_coast(), events=[{"when": "lgc.altitude_m < 3000", "crew": {"engine_stop": 1.0}}]))
    assert "events[0].when: lgc.altitude_m" in msg, msg
    msg = _refused(dict(_coast(), events=[{"when": "rr.range_m < 1000", "crew": {"engine_stop": 1.0}}]))
    assert "events[0].when: rr.range_m" in msg, msg
    msg = _refused(dict(_coast(), events=[{"at_s": 1.0, "crew": {"abort_stage": 1.0}}]))
    assert "events[0].crew.abort_stage" in msg, msg
    msg = _refused(dict(_coast(), crew={"timeline": [{"t_s": 1.0, "input": "rod_mode", "value": 1.0}]}))
    assert "crew.timeline[0].input: rod_mode" in msg, msg
    off = _descent()
    off["lgc"] = dict(off["lgc"], enabled=False)
    msg = _refused(dict(off, crew={"timeline": [{"t_s": 1.0, "input": "lpd_clicks", "value": 1.0}]}))
    assert "lpd_clicks" in msg, msg
    # with the LGC they are its inputs and channels
    scenario.build(scenario.parse(dict(_descent(), events=[{"when": "lgc.altitude_m < 3000",
                                                            "crew": {"rod_mode": 1.0}}]), "test"))


def test_values_that_were_accepted_and_then_flown_wrong_are_refused_naming_the_field():
    """(review, session 23) each was accepted and then gave a wrong or surprising run."""
    d = _coast()
    d["run"] = dict(d["run"], duration_s=15.0, record_rate_hz=0.1, base_rate_hz=20.0)   # ran to 20 s
    assert "duration_s (15) must be a whole number" in _refused(d)
    d = _coast()
    d["initial"] = {"state": {"position_m": [1.5e6, 0.0, 0.0], "velocity_mps": [0.0, 1600.0, 0.0]}}
    assert "initial.state: position_m must be outside the Moon" in _refused(d)    # a crash at t = 0
    d = _coast()
    d["initial"] = dict(d["initial"], attitude={"rates_degps": [1e300, 0.0, 0.0]})
    assert "initial.attitude.rates_degps" in _refused(d)                           # was a NaN at frame 0
    d = copy.deepcopy(BUILTIN["surface"])
    d["initial"] = dict(d["initial"], attitude={"pitch_deg": 10.0})
    assert "initial.attitude: a landed LEM stands on its gear" in _refused(d)     # was ignored
    d = _descent()
    d["run"] = dict(d["run"], base_rate_hz=15.0, record_rate_hz=1.0)
    assert "run.base_rate_hz: with the LGC" in _refused(d)                       # the DAP off its cycle
    d = _coast()
    d["imu"] = dict(d.get("imu", {}), params={"gyro": 1.0})
    assert "imu.params.gyro: 'gyro' is a group of parameters" in _refused(d)
    d = _descent()
    d["lgc"] = dict(d["lgc"], params={"surface": 1.0})
    assert "lgc.params.surface: 'surface' is not part of this scenario" in _refused(d)
    d = _coast()
    d["events"] = [{"at_s": 1.0, "set": {"imu.psa.b303_800_ps": 0.0}}]
    assert "did you mean 'imu.psa.b303_800_pps'" in _refused(d)


def test_the_cli_refuses_snapshots_off_a_record_or_of_an_alignment_and_unreadable_parquet(tmp_path):
    r = CliRunner().invoke(app, ["run", "coast", "--snapshot-at", "1.4", "--out", str(tmp_path), "--no-report"])
    assert r.exit_code == 2 and "--snapshot-at 1.4: not at a record" in r.output, r.output
    r = CliRunner().invoke(app, ["run", "align-surface", "--snapshot-at", "10", "--out", str(tmp_path), "--no-report"])
    assert r.exit_code == 2 and "an [alignment] run takes no snapshots" in r.output, r.output
    bad = tmp_path / "junk"
    bad.mkdir()
    (bad / "telemetry.parquet").write_bytes(b"not parquet at all")
    for args in (["plot", str(bad), "time_s"], ["compare", str(bad), str(bad)]):
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 2 and "not a readable lemsim Parquet file" in r.output, (args, r.output)
        assert "Traceback" not in r.output


def test_a_rendezvous_under_the_lems_j2_and_c22_against_the_csms_conic_is_refused():
    """The CSM flies a two-body conic: with J2 and C22 on the LEM alone the two part by ≈ 7.5 km
    along track per orbit (vehicle/csm.py), which program 3 would fly against."""
    d = copy.deepcopy(BUILTIN["rendezvous"])
    d["world"] = dict(d.get("world", {}), gravity="j2c22")
    assert 'world.gravity: a rendezvous needs gravity = "spherical"' in _refused(d)


def test_a_snapshot_the_run_never_reached_is_said_in_the_summary_and_on_the_console(tmp_path):
    """A run whose DPS runs dry at ≈ 1.4 s never reaches a snapshot at 6 s: it used to exit 0 with
    no snapshot and no word of it; a run that reaches both of its snapshots leaves no note."""
    d = _coast()
    d["run"] = dict(d["run"], duration_s=10.0)
    path = tmp_path / "short.toml"
    path.write_text(to_toml(d))
    r = CliRunner().invoke(app, ["run", str(path), "--snapshot-at", "4", "--snapshot-at", "10",
                                 "--out", str(tmp_path / "runs"), "--no-report"])
    assert r.exit_code == 0, r.output
    import json

    summary = json.loads((tmp_path / "runs" / d["name"] / "summary.json").read_text())
    assert "snapshots_not_taken_s" not in summary                            # both reached
    d["burns"] = [{"engine": "DPS", "start_s": 0.0, "duration_s": 600.0, "throttle": 1.0}]
    d["vehicle"] = dict(d.get("vehicle", {}), dps_propellant_kg=20.0)        # dry after ≈ 1.4 s
    path.write_text(to_toml(d))
    r = CliRunner().invoke(app, ["run", str(path), "--snapshot-at", "6", "--out", str(tmp_path / "runs"),
                                 "--no-report"])
    assert r.exit_code == 0, r.output
    summary = json.loads((tmp_path / "runs" / d["name"] / "summary.json").read_text())
    assert summary["end_reason"] == "DPS propellant out" and summary["snapshots_not_taken_s"] == [6.0]
    assert "no snapshot at 6 s" in r.output


def test_a_dispersion_about_a_nominal_that_is_not_finite_needs_its_centre():
    """``sequencer.staging_s`` is ∞ (no staging): a uniform ± half_width about it drew NaN for
    every run without a word; low and high (absolute) are fine."""
    d = _descent()
    d["dispersions"] = {"params": {"sequencer.staging_s": {"dist": "uniform", "half_width": 5.0}}}
    assert "dispersions.params.sequencer.staging_s.mean: the nominal value inf is not finite" in _refused(d)
    d["dispersions"] = {"params": {"sequencer.staging_s": {"dist": "truncated_normal", "sigma": 5.0,
                                                           "low": 100.0, "high": 200.0}}}   # centred on ∞ too
    assert "dispersions.params.sequencer.staging_s.mean: the nominal value inf is not finite" in _refused(d)
    d["dispersions"] = {"params": {"sequencer.staging_s": {"dist": "uniform", "low": 100.0, "high": 200.0}}}
    scenario.build(scenario.parse(d, "test"))
