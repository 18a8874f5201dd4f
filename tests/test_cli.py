"""The command line and the outputs of a run, from a user's scenario file."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from lemsim.cli import app
from lemsim.sim.recorder import read
from lemsim.sim.telemetry import all_channels

SCENARIO = """
name = "short-burn"
description = "A 40 s APS burn after staging in a 60 nmi orbit"
epoch_utc = "1969-07-21T17:54:00"
[run]
duration_s = 60.0
base_rate_hz = 20.0
record_rate_hz = 2.0
chunk_records = 50
[vehicle]
dps_propellant_kg = 300.0
stage_at_s = 5.0
[initial.orbit]
periapsis_altitude_nmi = 60.0
apoapsis_altitude_nmi = 60.0
inclination_deg = 178.75
[initial.attitude]
pitch_deg = -90.0
[[burns]]
engine = "APS"
start_s = 10.0
duration_s = 40.0
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli")
    path = tmp / "short.toml"
    path.write_text(SCENARIO)
    result = CliRunner().invoke(app, ["run", str(path), "--out", str(tmp / "runs")])
    assert result.exit_code == 0, result.output
    return tmp / "runs" / "short-burn", result.output


def test_run_writes_every_output(run_dir):
    out, printed = run_dir
    for name in ("telemetry.parquet", "summary.json", "report.html", "timeline.png", "ground_track.png"):
        assert (out / name).stat().st_size > 0, name
    assert "short-burn" in printed and "delta_v_mps" in printed
    tel = read(out / "telemetry.parquet")
    assert len(tel["time_s"]) == 121                       # 60 s at 2 Hz plus the epoch
    assert set(tel) == {c.name for c in all_channels()}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["end_reason"] == "end time" and summary["end_time_s"] == pytest.approx(60.0)


def test_aps_burn_after_staging_follows_the_rocket_equation(run_dir):
    out, _ = run_dir
    tel = read(out / "telemetry.parquet")
    t = tel["time_s"]
    staged_mass = tel["true.mass_kg"][(t > 6.0) & (t < 10.0)]
    assert np.ptp(staged_mass) < 1e-9                         # coasting, descent stage gone
    m0, m1 = staged_mass[0], tel["true.mass_kg"][-1]
    assert tel["aps.on"][t == 30.0][0] == 1.0 and tel["aps.on"][-1] == 0.0
    ve = 3030.0
    dv = tel["true.delta_v_mps"][-1]
    assert dv == pytest.approx(ve * np.log(m0 / m1), rel=1e-6)
    assert tel["dps.propellant_kg"][-1] == pytest.approx(300.0)   # left with the descent stage


def test_scenarios_and_channels_commands_list_what_exists():
    r = CliRunner().invoke(app, ["scenarios"])
    assert r.exit_code == 0 and "doi" in r.output and "coast" in r.output
    r = CliRunner().invoke(app, ["channels"])
    assert r.exit_code == 0 and "true.altitude_m" in r.output and "imu.gimbal_inner_rad" in r.output


def test_a_bad_scenario_exits_with_the_field_named(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENARIO.replace("dps_propellant_kg = 300.0", "dps_propellant_kg = -1.0"))
    r = CliRunner().invoke(app, ["run", str(bad), "--out", str(tmp_path)])
    assert r.exit_code == 2 and "vehicle.dps_propellant_kg" in r.output


def test_channels_prints_full_names_at_any_width_and_filters():
    from lemsim.sim.telemetry import all_channels

    r = CliRunner().invoke(app, ["channels"], terminal_width=40)
    assert r.exit_code == 0
    names = [line.split()[0] for line in r.output.splitlines()]
    assert names == [c.name for c in all_channels()]            # every name whole, one per line
    r = CliRunner().invoke(app, ["channels", "imu.gimbal_*"], terminal_width=40)
    assert [line.split()[0] for line in r.output.splitlines()] == \
        [c.name for c in all_channels() if c.name.startswith("imu.gimbal_")]
    r = CliRunner().invoke(app, ["channels", "velocity_x"])
    assert {line.split()[0] for line in r.output.splitlines()} == \
        {c.name for c in all_channels() if "velocity_x" in c.name}
    assert CliRunner().invoke(app, ["channels", "nothing-like-this"]).exit_code == 2


def test_one_unit_spelling_across_channel_names():
    """A unit has one spelling in the unit column and one suffix in names (m/s <-> _mps)."""
    from lemsim.sim.telemetry import UNIT_SUFFIX

    suffix_units = {}
    for c in all_channels():
        assert c.unit in UNIT_SUFFIX, (c.name, c.unit)
        suffix = UNIT_SUFFIX[c.unit]
        if suffix:
            assert c.name.endswith("_" + suffix), (c.name, c.unit)
            suffix_units.setdefault(suffix, set()).add(c.unit)
    assert all(len(u) == 1 for u in suffix_units.values())
    assert "mps" not in UNIT_SUFFIX and "degps" not in UNIT_SUFFIX   # suffixes are not units


def test_run_lists_every_file_and_plot_and_compare_overlay_runs(run_dir, tmp_path):
    out, printed = run_dir
    for name in ("telemetry.parquet", "summary.json", "scenario.toml", "report.html", "timeline.png"):
        assert f"  {name}" in printed
    assert "unit" in printed and "m/s" in printed
    png = tmp_path / "alt.png"
    r = CliRunner().invoke(app, ["plot", str(out), "true.altitude_m", "aps.*", "-o", str(png)])
    assert r.exit_code == 0, r.output
    assert png.read_bytes()[:4] == b"\x89PNG"
    r = CliRunner().invoke(app, ["plot", str(out), "true.altitude_mm"])
    assert r.exit_code == 2 and "did you mean true.altitude_m" in r.output
    cmp_png = tmp_path / "cmp.png"
    r = CliRunner().invoke(app, ["compare", str(out), str(out), "-c", "true.mass_kg", "-o", str(cmp_png)],
                           terminal_width=200)
    assert r.exit_code == 0, r.output
    assert cmp_png.read_bytes()[:4] == b"\x89PNG" and "delta_v_mps" in r.output
    assert CliRunner().invoke(app, ["plot", str(tmp_path), "true.altitude_m"]).exit_code == 2


def test_the_progress_bar_ends_where_the_run_ended(tmp_path):
    """5 kg of DPS propellant at full throttle from t = 1 s last a second or so: the run stops on
    propellant out by 3 s of a 60 s scenario, and the bar says so, not "1/60 s"."""
    f = tmp_path / "dry.toml"
    f.write_text(SCENARIO.replace("dps_propellant_kg = 300.0\nstage_at_s = 5.0", "dps_propellant_kg = 5.0")
                 .replace('engine = "APS"\nstart_s = 10.0', 'engine = "DPS"\nstart_s = 1.0'))
    r = CliRunner().invoke(app, ["run", str(f), "--out", str(tmp_path), "--no-report"], terminal_width=120)
    assert r.exit_code == 0, r.output
    summary = json.loads((tmp_path / "short-burn" / "summary.json").read_text())
    assert summary["end_reason"] == "DPS propellant out" and summary["end_time_s"] <= 3.0
    end = summary["end_time_s"]
    assert f"{end:,.0f}/{end:,.0f} s simulated" in r.output and "/60 s" not in r.output


def test_the_unit_table_of_names_agrees_with_the_channel_registry():
    from lemsim.sim.telemetry import UNIT_SUFFIX
    from lemsim.units import unit_of_name

    for unit, suffix in UNIT_SUFFIX.items():
        if suffix:
            assert unit_of_name(f"x_{suffix}") == unit, (unit, suffix)
    for c in all_channels():
        assert unit_of_name(c.name) in (c.unit, ""), c.name


def test_a_ratio_in_a_parameters_name_gets_the_ratios_unit_not_its_denominators():
    """``k_inner_vrms_per_radps`` is V rms per rad/s, ``second_order_per_mps2`` 1/(m/s²),
    ``temperature_mps2_per_degf`` m/s² per °F: a name ``…_per_<unit>`` must not be labelled with
    the unit of its denominator alone (as the suffix table did for seven sheet L and Q
    parameters). Every ``_per_`` name of docs/parameters.md is checked."""
    import re
    from pathlib import Path

    from lemsim.sim.paramdoc import unit_of
    from lemsim.units import unit_of_name

    names = set(re.findall(r"`(?:[a-z0-9_]+\.)*([a-z0-9_]+_per_[a-z0-9_]+)`",
                           (Path(__file__).parents[1] / "docs" / "parameters.md").read_text()))
    assert len(names) >= 20
    for name in names:
        denominator = unit_of_name("x_" + name.rsplit("_per_", 1)[1])
        if denominator:
            assert unit_of(name) != denominator, (name, unit_of(name))
    assert unit_of("k_inner_vrms_per_radps") == "V rms s/rad"
    assert unit_of("second_order_per_mps2") == "s^2/m"
    assert unit_of("temperature_mps2_per_degf") == "m/s^2/degF"
    assert unit_of("spiral_constant_per_rad") == "1/rad"
