"""The malfunction catalogue (sim/malfunctions.py): every entry, inserted alone (or with the
disturbing function it needs), has the effect its sentence says, checked against a closed form or
a sign; every path resolves to a leaf of a built scenario's SimParams with the right shape; the
generated document equals docs/malfunctions.md. Also the LGC's reactions (lgc/alarms.py) and the
seed items of sheet L that were missing (B325/B326 apart, B322/B324 gates, shaped disturbances).

One compile per subsystem: an IMU scan, an executive scan (no LGC), the radar measurement and
one LGC frame, each jitted once with params as arguments."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lemsim  # noqa: F401
from lemsim import frames
from lemsim.lgc import alarms as al
from lemsim.lgc import computer as lc
from lemsim.lgc.hardware import CrewInputs, Discretes, LgcInputs, LrReading
from lemsim.pgns import imu as I
from lemsim.pgns import temperature as T
from lemsim.pgns.cdu import CDU_LSB_RAD, angle_to_counts
from lemsim.pytree import replace
from lemsim.sensors import landing_radar as LR
from lemsim.sim import events as ev
from lemsim.sim import malfunctions as M
from lemsim.sim import scenario as sc
from lemsim.sim.state import Inputs
from lemsim.sim.step import step
from lemsim.units import DEG, MERU
from lemsim.vehicle import mass as mass_model
from lemsim.world.terrain import flat_terrain
from lemsim.world.moon import RADIUS_M

ROOT = Path(__file__).resolve().parents[1]
DT = 0.1
N = 60                      # IMU frames per run (6 s)
CHECKED: set[str] = set()   # entries whose effect a test below checks


def _f(x):
    return jnp.asarray(x, jnp.float64)


def checks(*names):
    for n in names:
        M.get(n)
        CHECKED.add(n)


@pytest.fixture(scope="module")
def built():
    return sc.build(sc.load("descent"))


# --- registry ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def rendezvous_params():
    """A built scenario whose SimParams carry the rendezvous radar (program 3)."""
    return sc.build(sc.load("rendezvous")).params


def test_every_path_resolves_to_a_leaf_of_a_built_scenario_with_its_shape(built, rendezvous_params):
    for m in M.MALFUNCTIONS:
        # the rendezvous radar is in the params of the program-3 scenarios only
        p = rendezvous_params if any(k.startswith("rendezvous_radar.") for k in m.sets) else built.params
        for path, value in m.sets.items():
            leaf, idx = M.split_path(path)
            whole = np.asarray(M.get_path(p, leaf))
            assert np.shape(M.get_path(p, path)) == np.shape(value), (m.name, path)
            if idx is not None:
                assert whole.ndim == 1 and idx < whole.shape[0]
        q = M.insert(p, m.name)
        for path, value in m.sets.items():
            np.testing.assert_array_equal(np.asarray(M.get_path(q, path)), np.asarray(value, float))
        back = M.remove(q, m.name, p)
        for a, b in zip(jax.tree_util.tree_leaves(back), jax.tree_util.tree_leaves(p)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert len({m.name for m in M.MALFUNCTIONS}) == len(M.MALFUNCTIONS)
    with pytest.raises(KeyError):
        M.get_path(p, "propulsion.rcs_jet_enabled[16]")
    with pytest.raises(KeyError):
        M.set_path(p, "imu.psa.nonexistent", 1.0)


def test_the_generated_document_equals_the_file():
    assert (ROOT / "docs" / "malfunctions.md").read_text() == M.markdown()


# --- the IMU (sheet L) --------------------------------------------------------------------------

@jax.jit
def _imu_run(params, state, body_from_m, omega, specific_force, cmd):
    t = DT * jnp.arange(1, N + 1)

    def body(s, k):
        a = omega * t[k]                 # a skew turn: every gimbal moves when omega ≠ 0
        g = frames.rot_x(a) @ frames.rot_y(a) @ frames.rot_z(a) @ body_from_m
        drive = I.ImuDrive(g, jnp.eye(3), _f([omega, omega, omega]), jnp.zeros(3), specific_force, t[k])
        return I.imu_update(params, s, drive, cmd, DT)
    return jax.lax.scan(body, state, jnp.arange(N))


def imu(params=None, g=None, omega=0.0, accel=(3.0, 2.0, 1.0), state=None, **cmd):
    p = I.ImuParams.default() if params is None else params
    g = np.eye(3) if g is None else g
    d0 = I.ImuDrive(_f(g), jnp.eye(3), jnp.zeros(3), jnp.zeros(3), _f(accel), _f(0.0))
    # the state always comes from the nominal params: the malfunction is inserted as the run starts,
    # as an event would insert it mid-run (nothing of it may live in the state)
    s = jax.jit(I.imu_initial_state)(I.ImuParams.default(), d0) if state is None else state
    c = replace(I.ImuCommands.default(), **{k: _f(v) for k, v in cmd.items()})
    s, tel = _imu_run(p, s, _f(g), _f(omega), _f(accel), c)
    return s, {k: np.asarray(v) for k, v in tel.items()}


def under(field, obj, *names, **leaves):
    """``obj`` (the SimParams field ``field``) with the entries inserted through their registry
    paths (``field.…``), plus ``leaves`` (``name__sub`` for ``name.sub``)."""
    root_cls = dataclasses.make_dataclass("Root", [(field, object)], frozen=True)
    r = root_cls(obj)
    for n in names:
        r = M.insert(r, n)
    for path, v in leaves.items():
        r = M.set_path(r, f"{field}." + path.replace("__", "."), v)
    return getattr(r, field)


def imu_with(*names, base=None, **leaves):
    return under("imu", I.ImuParams.default() if base is None else base, *names, **leaves)


TIMES = DT * np.arange(1, N + 1)
RATE = 0.1 * DEG


def test_3k2_reference_lost_the_platform_drifts_at_the_disturbing_rate():
    checks("imu-3k2-timing-loss", "imu-3k2-feedback-loss", "imu-reference-loss-disturbance")
    for loss in ("imu-3k2-timing-loss", "imu-3k2-feedback-loss"):
        _, tel = imu(imu_with(loss, "imu-reference-loss-disturbance"))
        np.testing.assert_allclose(tel["imu.drift_theta_rad"], RATE * TIMES, rtol=1e-12)   # θ = θ̇₂ t
        assert np.all(tel["psa.b320_3k2_reference"] == 0.0) and np.all(tel["psa.b330_fim"] == 1.0)
        # no PIPA reference: no pulses after the first frame (its trapezoid still holds the last good sample)
        assert np.all(np.diff(tel["pipa.x_counts"]) == 0.0)
    _, tel = imu(imu_with("imu-reference-loss-disturbance"))          # alone: gated off (1 − B320 = 0)
    assert np.all(tel["imu.drift_theta_rad"] == 0.0)


def test_minus_28vdc_lost_gates_the_amplifier_disturbance_and_both_aligns_but_not_the_fim():
    checks("imu-minus28vdc-loss", "imu-amplifier-loss-disturbance")
    _, tel = imu(imu_with("imu-minus28vdc-loss", "imu-amplifier-loss-disturbance"))
    np.testing.assert_allclose(tel["imu.drift_theta_rad"], RATE * TIMES, rtol=1e-12)
    assert np.all(tel["psa.b322_minus28vdc"] == 0.0) and np.all(tel["psa.b330_fim"] == 0.0)
    _, tel = imu(imu_with("imu-amplifier-loss-disturbance"))
    assert np.all(tel["imu.drift_theta_rad"] == 0.0)
    # coarse align needs B322: a commanded 0.05 rad coarse align does not slew
    _, ok = imu(coarse_align_enable=1.0, coarse_align_errors_rad=[0.05, 0.0, 0.0])
    _, no = imu(imu_with("imu-minus28vdc-loss"), coarse_align_enable=1.0, coarse_align_errors_rad=[0.05, 0.0, 0.0])
    np.testing.assert_allclose(ok["imu.drift_theta_rad"][-1], 0.05, atol=1.0 * DEG)   # within tolerance
    assert np.all(no["imu.drift_theta_rad"] == 0.0)
    # and so does fine align: the gimbal servo amplifiers follow the torqued gyros (L.3330)
    fine = {"fine_align_enable": 1.0, "fine_align_errors_rad": [0.3 * DEG, 0.0, 0.0]}
    _, ok = imu(**fine)
    _, no = imu(imu_with("imu-minus28vdc-loss"), **fine)
    assert abs(ok["imu.drift_theta_rad"][-1]) >= 0.25 * DEG                            # slews without the loss
    assert np.all(no["imu.drift_theta_rad"] == 0.0)


def test_800cps_lost_spin_supply_and_fim_and_cooling():
    checks("imu-800cps-loss", "imu-spin-loss-disturbance")
    _, tel = imu(imu_with("imu-800cps-loss", "imu-spin-loss-disturbance"))
    for b in ("psa.b321_800cps", "psa.b325_800cps_phase0", "psa.b326_800cps_phase90"):
        assert np.all(tel[b] == 0.0)
    assert np.all(tel["psa.b330_fim"] == 1.0)
    np.testing.assert_allclose(tel["imu.delta_temperature_degf"], -0.005 * TIMES, rtol=1e-12)   # L-21b
    np.testing.assert_allclose(tel["imu.drift_theta_rad"], RATE * TIMES, rtol=1e-12)


def test_one_spin_phase_lost_alone_fim_and_spin_disturbance_only():
    checks("imu-spin-phase0-loss", "imu-spin-phase90-loss")
    for loss, lost, kept in (("imu-spin-phase0-loss", "psa.b325_800cps_phase0", "psa.b326_800cps_phase90"),
                             ("imu-spin-phase90-loss", "psa.b326_800cps_phase90", "psa.b325_800cps_phase0")):
        # spin and amplifier disturbances both set: only the spin one may act (B321 stays)
        p = imu_with(loss, "imu-spin-loss-disturbance", amplifier_loss_rates_radps=[0.0, 5 * RATE, 0.0])
        _, tel = imu(p)
        assert np.all(tel[lost] == 0.0) and np.all(tel[kept] == 1.0) and np.all(tel["psa.b321_800cps"] == 1.0)
        assert np.all(tel["psa.b330_fim"] == 1.0)
        np.testing.assert_allclose(tel["imu.drift_theta_rad"], RATE * TIMES, rtol=1e-12)
        np.testing.assert_allclose(tel["imu.drift_psi_rad"], 0.0, atol=1e-15)
        assert tel["pipa.x_counts"][-1] > 0                          # 3.2 kc still there: PIPAs count


def test_operate_power_lost_everything_off_and_turn_on_cage():
    checks("imu-operate-power-fail")
    s, tel = imu(imu_with("imu-operate-power-fail", "imu-reference-loss-disturbance"))
    assert np.all(tel["psa.b323_operate_28vdc"] == 0.0) and np.all(np.diff(tel["pipa.x_counts"]) == 0.0)
    np.testing.assert_allclose(tel["imu.drift_theta_rad"], RATE * TIMES, rtol=1e-12)
    _, tel = imu(I.ImuParams.default(), state=s)                         # removed: turn-on cage
    assert np.all(tel["imu.b336_cage"] == 1.0)


def test_standby_power_lost_stops_the_temperature_recovery():
    checks("imu-standby-power-fail")
    base = replace(I.ImuParams.default(), temperature=replace(T.TemperatureParams.default(),
                                                             recovery_rate_per_s=_f(0.1)))
    d0 = I.ImuDrive(jnp.eye(3), jnp.eye(3), jnp.zeros(3), jnp.zeros(3), _f([3.0, 2.0, 1.0]), _f(0.0))
    s0 = replace(jax.jit(I.imu_initial_state)(base, d0), delta_temp_degf=_f(2.0))
    _, ok = imu(base, state=s0)
    _, no = imu(imu_with("imu-standby-power-fail", base=base), state=s0)
    np.testing.assert_allclose(ok["imu.delta_temperature_degf"], 2.0 * np.exp(-0.1 * TIMES), rtol=1e-12)
    np.testing.assert_array_equal(no["imu.delta_temperature_degf"], 2.0)
    assert np.all(no["psa.b324_standby_28vdc"] == 0.0)


def test_servo_error_insertions_trip_their_fim_bits():
    checks("imu-inner-servo-error", "imu-middle-servo-error", "imu-outer-servo-error")
    for name, bit in (("imu-inner-servo-error", "psa.b328_inner_servo_error"),
                      ("imu-middle-servo-error", "psa.b329_middle_servo_error"),
                      ("imu-outer-servo-error", "psa.b327_outer_servo_error")):
        _, tel = imu(imu_with(name))
        assert np.all(tel[bit] == 1.0) and np.all(tel["psa.b330_fim"] == 1.0), name
    _, tel = imu()
    assert np.all(tel["psa.b330_fim"] == 0.0)


def test_cage_insert_zeroes_the_gimbals_and_alignment_failures_stop_the_slews():
    checks("imu-cage", "imu-coarse-align-fail", "imu-fine-align-fail")
    g = frames.rot_z(0.3) @ frames.rot_y(0.2)
    _, free = imu(g=np.asarray(g))
    _, caged = imu(imu_with("imu-cage"), g=np.asarray(g))
    assert abs(free["imu.gimbal_middle_rad"][-1]) > 0.2
    assert np.all(caged["imu.b336_cage"] == 1.0)
    for k in ("inner", "middle", "outer"):
        assert np.all(caged[f"imu.gimbal_{k}_rad"] == 0.0)
    _, no = imu(imu_with("imu-coarse-align-fail"), coarse_align_enable=1.0, coarse_align_errors_rad=[0.05, 0, 0])
    assert np.all(no["imu.drift_theta_rad"] == 0.0)
    # fine align: 0.1 °/s toward 1e-3 rad (reached in 0.57 s); failed: nothing
    _, ok = imu(fine_align_enable=1.0, fine_align_errors_rad=[1e-3, 0, 0])
    _, no = imu(imu_with("imu-fine-align-fail"), fine_align_enable=1.0, fine_align_errors_rad=[1e-3, 0, 0])
    assert abs(ok["imu.drift_theta_rad"][-1] - 1e-3) < 100 / 206264.8
    assert np.all(no["imu.drift_theta_rad"] == 0.0)


def test_disturbance_shapes_step_ramp_sinusoid_closed_forms():
    checks("imu-disturbance-step", "imu-disturbance-ramp", "imu-disturbance-sinusoid")
    t0, period = 1.0, 4.0
    extra = dict(disturbance_start_s=[t0] * 3, disturbance_period_s=[period] * 3)
    tau = np.maximum(TIMES - t0, 0.0)
    _, tel = imu(imu_with("imu-3k2-timing-loss", "imu-reference-loss-disturbance", "imu-disturbance-step", **extra))
    np.testing.assert_allclose(tel["imu.drift_theta_rad"], RATE * tau, rtol=1e-9, atol=1e-15)
    _, tel = imu(imu_with("imu-3k2-timing-loss", "imu-reference-loss-disturbance", "imu-disturbance-ramp", **extra))
    np.testing.assert_allclose(tel["imu.drift_theta_rad"], RATE * tau ** 2 / (2 * period), rtol=1e-9, atol=1e-15)
    _, tel = imu(imu_with("imu-3k2-timing-loss", "imu-reference-loss-disturbance", "imu-disturbance-sinusoid",
                          **extra))
    want = RATE * period / (2 * np.pi) * (1 - np.cos(2 * np.pi * tau / period))
    np.testing.assert_allclose(tel["imu.drift_theta_rad"], want, atol=2e-3 * RATE * period)
    # default shape: the constant of before
    f = I.disturbance_shape_factor(_f([0.0, 0.0, 0.0]), _f([5.0] * 3), _f([1.0] * 3), _f(0.0))
    np.testing.assert_array_equal(np.asarray(f), 1.0)


def test_gyro_drift_and_accelerometer_bias_entries():
    checks(*[f"gyro-{a}-drift" for a in "xyz"], *[f"accel-{a}-bias" for a in "xyz"])
    for i, a in enumerate("xyz"):
        _, tel = imu(imu_with(f"gyro-{a}-drift"), accel=(0.0, 0.0, 0.0))
        mis = tel[f"imu.misalignment_{a}_arcsec"][-1] * math.pi / (180 * 3600)
        np.testing.assert_allclose(abs(mis), 100 * MERU * TIMES[-1], rtol=1e-6)     # angle = ω t
        _, tel = imu(imu_with(f"accel-{a}-bias"), accel=(0.0, 0.0, 0.0))
        # v = b (t − dt/2): inserted at the start, the first frame's trapezoid has half of it
        np.testing.assert_allclose(tel[f"pipa.v_{a}_mps"][-1], 0.01 * (TIMES[-1] - DT / 2), rtol=1e-9)


def test_pipa_entries_fail_degrade_zero_limit_and_b18():
    names = ([f"pipa-{a}-fail" for a in "xyz"] + [f"pipa-{a}-degrade" for a in "xyz"]
             + [f"accel-{a}-output-zero" for a in "xyz"] + [f"pipa-{a}-limit-fail" for a in "xyz"] + ["pipa-fail"])
    checks(*names)
    accel = np.array([3.0, 2.0, 1.0])
    _, nom = imu(accel=accel)
    np.testing.assert_allclose([nom[f"pipa.v_{a}_mps"][-1] for a in "xyz"], accel * TIMES[-1], rtol=1e-9)
    for i, a in enumerate("xyz"):
        others = [b for b in "xyz" if b != a]
        _, tel = imu(imu_with(f"pipa-{a}-fail"))
        assert np.all(tel[f"pipa.{a}_counts"] == 0.0) and np.all(tel[f"pipa.dv_{a}_mps"] == 0.0)   # ΔV = 0
        for b in others:
            np.testing.assert_array_equal(tel[f"pipa.{b}_counts"], nom[f"pipa.{b}_counts"])
        _, tel = imu(imu_with(f"pipa-{a}-degrade"))
        np.testing.assert_allclose(tel[f"pipa.v_{a}_mps"][-1], (accel[i] + 0.1 / 2.0) * TIMES[-1], rtol=1e-9)
        _, tel = imu(imu_with(f"accel-{a}-output-zero"))       # half the first frame's sample, then nothing
        assert tel[f"pipa.{a}_counts"][0] == math.floor(0.5 * accel[i] * DT / 0.01 + 1e-9)
        assert np.all(np.diff(tel[f"pipa.{a}_counts"]) == 0.0)
        _, tel = imu(imu_with(f"pipa-{a}-limit-fail"))
        bit = f"pipa.b{12 + i}_{a}_limit"
        k = int(round(2.0 / DT)) - 1                                # end of the first 2-s computer cycle
        assert np.all(tel[bit][:k] == 0.0) and np.all(tel[bit][k:] == 1.0) and np.all(tel["pipa.b18_fail"][k:] == 1.0)
    _, tel = imu(imu_with("pipa-fail"))
    assert np.all(tel["pipa.b18_fail"] == 1.0) and np.all(nom["pipa.b18_fail"] == 0.0)


def test_temperature_entries():
    checks("imu-glycol-fail", "imu-temp-out-of-limits")
    _, tel = imu(imu_with("imu-glycol-fail"))
    np.testing.assert_allclose(tel["imu.delta_temperature_degf"], 0.01 * TIMES, rtol=1e-12)
    tp = replace(T.TemperatureParams.default(), b627_glycol_failed=_f(1.0))
    d = T.temperature_step(tp, _f(0.0), 1.0, 499.0)
    assert float(T.temperatures(tp, d)[2]) == 0.0
    assert float(T.temperatures(tp, T.temperature_step(tp, d, 1.0, 1.0))[2]) == 1.0   # B5 at 500 s
    _, tel = imu(imu_with("imu-temp-out-of-limits"))
    assert np.all(tel["imu.b5_temp_out_of_limits"] == 1.0)


def test_cdu_entries_offset_hold_and_hvdc():
    names = [f"cdu-{g}-{k}" for g in ("inner", "middle", "outer")
             for k in ("cos-loss", "fine-error", "coarse-error", "read-counter")] + ["cdu-hvdc-loss"]
    checks(*names)
    g = np.asarray(frames.rot_z(0.3) @ frames.rot_y(0.2))
    w = 0.02                                                         # body turning about Z: gimbals move
    _, nom = imu(g=g, omega=w)
    keys = ("cdu.inner_counts", "cdu.middle_counts", "cdu.outer_counts")
    for gi, gim in enumerate(("inner", "middle", "outer")):
        for kind, off in (("cos-loss", math.pi), ("fine-error", 1.0 * DEG), ("coarse-error", 20.0 * DEG)):
            _, tel = imu(imu_with(f"cdu-{gim}-{kind}"), g=g, omega=w)
            assert np.all(tel["cdu.b60_iss_cdu_fail"] == 1.0)
            d = (tel[keys[gi]] - nom[keys[gi]] - off / CDU_LSB_RAD + 32768) % 65536 - 32768
            assert np.all(np.abs(d) <= 1.0), (gim, kind)                          # offset ± 1 count
            for j in set(range(3)) - {gi}:
                np.testing.assert_array_equal(tel[keys[j]], nom[keys[j]])
        _, tel = imu(imu_with(f"cdu-{gim}-read-counter"), g=g, omega=w)
        assert len(np.unique(tel[keys[gi]])) == 1 and len(np.unique(nom[keys[gi]])) > 1
        assert np.all(tel["cdu.b60_iss_cdu_fail"] == 1.0)
    _, tel = imu(imu_with("cdu-hvdc-loss"), g=g)
    assert all(np.all(tel[k] == 0.0) for k in keys) and np.all(tel["cdu.b60_iss_cdu_fail"] == 1.0)
    assert np.all(nom["cdu.b60_iss_cdu_fail"] == 0.0)


# --- the landing radar ---------------------------------------------------------------------------

_lr = jax.jit(LR.landing_radar_measure)


def _radar(params, key=0):
    """The LM 3 km above a flat Moon, thrust axis along the local vertical (beams on the ground)."""
    h = 3_000.0
    pos = _f([RADIUS_M + h, 0.0, 0.0])
    vel = _f([-30.0, 0.0, 10.0])
    g = jnp.eye(3)
    return _lr(params, jax.random.key(key), pos, vel, g, jnp.eye(3), jnp.zeros(3), flat_terrain(RADIUS_M), _f(1.0))


def _lr_params(*names):
    return under("landing_radar", LR.LandingRadarParams.default(), *names)


def test_landing_radar_entries():
    checks("lr-fail", "lr-altitude-fail", "lr-velocity-fail", "lr-dropouts", "lr-antenna-stuck")
    nom = _radar(_lr_params())
    assert float(nom.altitude_good) == 1.0 and float(nom.velocity_good) == 1.0 and float(nom.slant_range_m) > 0
    m = _radar(_lr_params("lr-fail"))
    assert float(m.altitude_good) == 0.0 and float(m.velocity_good) == 0.0 and float(m.slant_range_m) == 0.0
    m = _radar(_lr_params("lr-altitude-fail"))
    assert (float(m.altitude_good), float(m.velocity_good)) == (0.0, 1.0)
    m = _radar(_lr_params("lr-velocity-fail"))
    assert (float(m.altitude_good), float(m.velocity_good)) == (1.0, 0.0)
    assert np.all(np.asarray(m.velocity_antenna_mps) == 0.0)
    p = _lr_params("lr-dropouts")
    good = np.array([float(_radar(p, k).altitude_good) for k in range(200)])
    assert abs(good.mean() - 0.5) < 3 * math.sqrt(0.25 / 200)          # Bernoulli(0.5), 3σ
    p = _lr_params("lr-antenna-stuck")
    assert float(LR.antenna_position_actual(p, 2.0)) == 1.0
    assert float(LR.antenna_position_actual(_lr_params(), 2.0)) == 2.0


def test_rendezvous_radar_entries(rendezvous_params):
    """RR failed and transponder off: no signal, no data good, zero outputs; the range bias reads
    the range 100 m long and the shaft bias moves the shaft reading by 5 mrad (noise-free,
    unquantised reading of a CSM 20 km ahead on the boresight)."""
    from lemsim.sensors import rendezvous_radar as RR
    checks("rr-fail", "rr-transponder-off", "rr-range-bias", "rr-shaft-bias")
    base = replace(rendezvous_params.rendezvous_radar, quantize=_f(0.0), range_noise_m=_f(0.0),
                   range_noise_fraction=_f(0.0), range_rate_noise_mps=_f(0.0), angle_noise_rad=_f(0.0))
    lem_r = jnp.array([RADIUS_M + 20_000.0, 0.0, 0.0])
    csm_r = lem_r + jnp.array([0.0, 0.0, 20_000.0])                    # body +Z: S = T = 0

    def read(p):
        st = RR.RrState(shaft_rad=_f(0.0), trunnion_rad=_f(0.0), lock_timer_s=_f(100.0))
        _, m = RR.rendezvous_radar_update(p, st, jnp.zeros(2, jnp.uint32), 0, lem_r, jnp.zeros(3), jnp.eye(3),
                                          csm_r, jnp.zeros(3), RR.RrCommand.track(), 0.1)
        return m

    def with_(name):
        q = replace(rendezvous_params, rendezvous_radar=base)
        return M.insert(q, name).rendezvous_radar

    nom = read(base)
    assert float(nom.data_good) == 1.0 and abs(float(nom.range_m) - 20_000.0) < 1e-6
    for name in ("rr-fail", "rr-transponder-off"):
        m = read(with_(name))
        assert float(m.signal) == 0.0 and float(m.data_good) == 0.0 and float(m.range_m) == 0.0
    assert abs(float(read(with_("rr-range-bias")).range_m) - 20_100.0) < 1e-6
    assert abs(float(read(with_("rr-shaft-bias")).shaft_rad) - float(nom.shaft_rad) - 0.005) < 1e-9


# --- engines and jets through the executive (a scenario without an LGC) -------------------------

K = 20                          # frames per executive run


@jax.jit
def _exec_run(p, s, u):
    s, _ = jax.lax.scan(lambda st, _: (step(p, st, u), None), s, None, length=K)
    return s


@pytest.fixture(scope="module")
def coast():
    return sc.build(sc.load("coast"))


def _inputs(**kw):
    u = Inputs.none()
    return replace(u, manual=_f(1.0), **{k: _f(v) for k, v in kw.items()})


def _prop(p, *names):
    for n in names:
        p = M.insert(p, n)
    return p


def test_dps_failure_and_stuck_throttle(coast):
    checks("dps-fail", "dps-throttle-stuck")
    p, s = coast.params, coast.state
    off = _exec_run(p, s, _inputs())
    on = _exec_run(p, s, _inputs(dps_on=1.0, dps_throttle=0.3))
    failed = _exec_run(_prop(p, "dps-fail"), s, _inputs(dps_on=1.0, dps_throttle=0.3))
    np.testing.assert_array_equal(np.asarray(failed.lem.velocity_mps), np.asarray(off.lem.velocity_mps))
    assert float(jnp.linalg.norm(on.lem.velocity_mps - off.lem.velocity_mps)) > 0.1
    stuck = _exec_run(_prop(p, "dps-throttle-stuck"), s, _inputs(dps_on=1.0, dps_throttle=0.3))
    ftp = _exec_run(p, s, _inputs(dps_on=1.0, dps_throttle=0.93))
    np.testing.assert_array_equal(np.asarray(stuck.lem.velocity_mps), np.asarray(ftp.lem.velocity_mps))
    assert float(stuck.dps_throttle) > 0.9


def test_aps_failure(coast):
    checks("aps-fail")
    p, s = coast.params, coast.state
    off = _exec_run(p, s, _inputs(stage=1.0))
    on = _exec_run(p, s, _inputs(stage=1.0, aps_on=1.0))
    failed = _exec_run(_prop(p, "aps-fail"), s, _inputs(stage=1.0, aps_on=1.0))
    np.testing.assert_array_equal(np.asarray(failed.lem.velocity_mps), np.asarray(off.lem.velocity_mps))
    mass = float(mass_model.mass_properties(p.mass, s.lem.dps_propellant_kg, s.lem.aps_propellant_kg,
                                            s.lem.rcs_propellant_kg, 1.0).mass_kg)
    dv = float(jnp.linalg.norm(on.lem.velocity_mps - off.lem.velocity_mps))
    # the APS builds up with τ = aps_response_s: impulse F (t − τ (1 − e^(−t/τ)))
    t_on, tau = K * float(p.dt_s), float(p.propulsion.aps_response_s)
    np.testing.assert_allclose(dv, float(p.propulsion.aps_thrust_n) / mass * (t_on - tau * (1.0 - np.exp(-t_on / tau))),
                               rtol=2e-3)


def test_rcs_jets_failed_off_and_stuck_on_torque_signs(coast):
    checks(*[f"rcs-jet-{j + 1:02d}-failed-off" for j in range(16)], *[f"rcs-jet-{j + 1:02d}-stuck-on" for j in range(16)])
    p, s = coast.params, coast.state
    pp = p.propulsion
    mp = mass_model.mass_properties(p.mass, s.lem.dps_propellant_kg, s.lem.aps_propellant_kg,
                                    s.lem.rcs_propellant_kg, 0.0)
    inv_i = np.linalg.inv(np.asarray(mp.inertia_kgm2))
    t_run = K * float(p.dt_s)
    w0 = np.asarray(_exec_run(p, s, _inputs()).lem.omega_body_radps)
    for j in range(16):
        # closed form: Δω ≈ I⁻¹ ((r_j − cg) × F d_j) t (rates stay small)
        tau = np.cross(np.asarray(pp.rcs_jet_position_m[j]) - np.asarray(mp.cg_m),
                       float(pp.rcs_thrust_n) * np.asarray(pp.rcs_jet_direction[j]))
        want = inv_i @ tau * t_run
        stuck = np.asarray(_exec_run(_prop(p, f"rcs-jet-{j + 1:02d}-stuck-on"), s, _inputs()).lem.omega_body_radps) - w0
        np.testing.assert_allclose(stuck, want, rtol=0.02, atol=5e-3 * np.abs(want).max())   # ω×Iω coupling
        req = np.zeros(16)
        req[j] = 10.0
        fired = np.asarray(_exec_run(p, s, _inputs(rcs_request_s=req)).lem.omega_body_radps) - w0
        np.testing.assert_allclose(fired, want, rtol=0.02, atol=5e-3 * np.abs(want).max())
        dead = np.asarray(_exec_run(_prop(p, f"rcs-jet-{j + 1:02d}-failed-off"), s,
                                    _inputs(rcs_request_s=req)).lem.omega_body_radps) - w0
        np.testing.assert_array_equal(dead, 0.0)


# --- the LGC reacts (lgc/alarms.py) --------------------------------------------------------------

@pytest.fixture(scope="module")
def lgc_frame():
    return jax.jit(lc.lgc_frame)


def _lgc_inputs(s, **disc):
    d = replace(Discretes.none(), **{k: _f(v) for k, v in disc.items()})
    lr = LrReading.none()
    return LgcInputs(time_s=_f(0.0), pipa_counts=s.imu.pipa.counts, cdu_counts=s.imu.cdu_counts, lr=lr,
                     crew=CrewInputs.none(), discretes=d)


def test_attitude_lost_stops_the_dap_and_pipa_fail_makes_the_navigation_coast(built, lgc_frame):
    p, s = built.params, built.state
    dt = p.dt_s
    # an attitude error of 5° about body X in the CDU angles: the DAP fires jets, unless NO ATT
    cdu = angle_to_counts(s.imu.gimbal_angles_rad + _f([0.0, 0.0, 5.0 * DEG]))
    inp = replace(_lgc_inputs(s), cdu_counts=cdu)
    frame = jnp.asarray(0, s.frame.dtype)
    ok = lgc_frame(p.lgc, s.lgc, inp, frame, dt, s.refsmmat)
    assert float(jnp.sum(ok.jets_s)) > 0.0 and float(ok.alarms.no_att) == 0.0
    for disc in ({"imu_fail": 1.0}, {"cdu_fail": 1.0}, {"imu_caged": 1.0}, {"imu_operate": 0.0}):
        bad = lgc_frame(p.lgc, s.lgc, replace(inp, discretes=replace(inp.discretes, **{k: _f(v) for k, v in disc.items()})),
                        frame, dt, s.refsmmat)
        assert float(jnp.sum(bad.jets_s)) == 0.0 and float(bad.alarms.no_att) == 1.0, disc
    # PIPA fail: a 100-count X pulse burst gives ΔV = 1 m/s along platform X, unless B18 is set
    inp = replace(_lgc_inputs(s), pipa_counts=s.imu.pipa.counts + _f([100.0, 0.0, 0.0]))
    period = lc.lgc_period_frames(dt, s.frame.dtype)
    nominal = lgc_frame(p.lgc, s.lgc, inp, period, dt, s.refsmmat)
    coasted = lgc_frame(p.lgc, s.lgc, replace(inp, discretes=replace(inp.discretes, pipa_fail=_f(1.0))),
                        period, dt, s.refsmmat)
    dv = np.asarray(nominal.nav.velocity_mps - coasted.nav.velocity_mps)
    # (the 1 m/s moves r by 1 m in the cycle: the gravity difference is ~1e-6 m/s)
    np.testing.assert_allclose(dv, np.asarray(s.refsmmat).T @ [1.0, 0.0, 0.0], atol=1e-5)
    np.testing.assert_array_equal(np.asarray(coasted.nav.pipa_counts), np.asarray(inp.pipa_counts))
    assert float(coasted.alarms.code) == 777 and float(coasted.alarms.prog) == 1.0
    assert float(nominal.alarms.code) == 0.0 and float(nominal.alarms.prog) == 0.0


def test_radar_data_not_good_no_update_and_delta_h_stops(built, lgc_frame):
    p, s = built.params, built.state
    period = lc.lgc_period_frames(p.dt_s, s.frame.dtype)
    h = 1000.0
    good = LrReading(slant_range_m=_f(h), velocity_antenna_mps=jnp.zeros(3), altitude_good=_f(1.0),
                     velocity_good=_f(0.0), antenna_position=_f(1.0), fresh=_f(1.0))
    inp = replace(_lgc_inputs(s), lr=good)
    a = lgc_frame(p.lgc, s.lgc, inp, period, p.dt_s, s.refsmmat)
    b = lgc_frame(p.lgc, s.lgc, replace(inp, lr=replace(good, altitude_good=_f(0.0), slant_range_m=_f(0.0))),
                  period, p.dt_s, s.refsmmat)
    assert float(a.lr_altitude_good) == 1.0 and abs(float(a.delta_h_m)) > 1.0   # a 1 km reading from orbit
    assert float(b.lr_altitude_good) == 0.0 and float(b.delta_h_m) == 0.0
    np.testing.assert_array_equal(np.asarray(b.nav.position_m),
                                  np.asarray(lgc_frame(p.lgc, s.lgc, _lgc_inputs(s), period, p.dt_s,
                                                       s.refsmmat).nav.position_m))


def test_iss_warning_codes_lamps_and_antenna_alarm():
    p = al.AlarmParams.default()
    base = LgcInputs(time_s=_f(0.0), pipa_counts=jnp.zeros(3), cdu_counts=jnp.zeros(3), lr=LrReading.none(),
                     crew=CrewInputs.none(), discretes=Discretes.none())
    args = (jnp.asarray(True), jnp.asarray(True), jnp.asarray(True), jnp.asarray(True), _f(1.0), _f(1.0), _f(1.0),
            _f(2.0))
    want = {(0, 0, 1): 777, (0, 1, 0): 3777, (0, 1, 1): 4777, (1, 0, 0): 7777, (1, 0, 1): 10777,
            (1, 1, 0): 13777, (1, 1, 1): 14777}
    for (i, c, q), code in want.items():
        d = replace(Discretes.none(), imu_fail=_f(i), cdu_fail=_f(c), pipa_fail=_f(q))
        a = al.alarm_frame(p, al.AlarmState.initial(), replace(base, discretes=d), *args)
        assert float(a.code) == code and float(a.iss_warning) == 1.0 and float(a.count) == 1.0
    a = al.alarm_frame(p, al.AlarmState.initial(), base, *args)
    assert float(a.iss_warning) == 0.0 and float(a.prog) == 0.0 and float(a.alt) == 0.0
    d = replace(Discretes.none(), gimbal_lock=_f(1.0), temp_out_of_limits=_f(1.0))
    a = al.alarm_frame(p, al.AlarmState.initial(), replace(base, discretes=d), jnp.asarray(True), jnp.asarray(True),
                       jnp.asarray(True), jnp.asarray(True), _f(0.0), _f(1.0), _f(1.0), _f(2.0))
    assert (float(a.gimbal_lock), float(a.temp), float(a.alt), float(a.vel)) == (1.0, 1.0, 1.0, 0.0)
    # a program using the IMU with its operate power off: 00214, once per episode
    off = replace(base, discretes=replace(Discretes.none(), imu_operate=_f(0.0)))
    a = al.alarm_frame(p, al.AlarmState.initial(), off, *args)
    a = al.alarm_frame(p, a, off, *args)
    assert float(a.code) == 214 and float(a.count) == 1.0 and float(a.no_att) == 1.0
    idle = (jnp.asarray(True), jnp.asarray(False)) + args[2:]
    assert float(al.alarm_frame(p, al.AlarmState.initial(), off, *idle).count) == 0.0
    # LR antenna stuck at 1 while the LGC commands 2: 00523 once
    lr = replace(LrReading.none(), fresh=_f(1.0), antenna_position=_f(1.0))
    a = al.alarm_frame(p, al.AlarmState.initial(), replace(base, lr=lr), *args[:6], _f(2.0), _f(2.0))
    a = al.alarm_frame(p, a, replace(base, lr=lr), *args[:6], _f(2.0), _f(2.0))
    assert float(a.code) == 523 and float(a.count) == 1.0


def test_cycle_steal_overflows_the_executive_at_the_closed_form_cycle():
    checks("lgc-cycle-steal")
    lgc_like = dataclasses.make_dataclass("L", [("alarms", object)], frozen=True)
    ap = under("lgc", lgc_like(al.AlarmParams.default()), "lgc-cycle-steal").alarms
    base = LgcInputs(time_s=_f(0.0), pipa_counts=jnp.zeros(3), cdu_counts=jnp.zeros(3), lr=LrReading.none(),
                     crew=CrewInputs.none(), discretes=Discretes.none())
    load = float(ap.base_load_fraction + ap.guidance_load_fraction + ap.cycle_steal_fraction)
    first = math.floor(float(ap.core_set_capacity_s) / ((load - 1.0) * 2.0)) + 1   # backlog (L−1)·2 s per cycle
    for params, expect in ((ap, first), (al.AlarmParams.default(), None)):
        a = al.AlarmState.initial()
        seen = None
        for k in range(1, 60):
            a = al.alarm_frame(params, a, base, jnp.asarray(True), jnp.asarray(True), jnp.asarray(True),
                               jnp.asarray(False), _f(1.0), _f(1.0), _f(1.0), _f(2.0))
            if seen is None and float(a.code) == 1202:
                seen = k
        if expect is None:
            assert seen is None and float(a.count) == 0.0
        else:
            assert seen in (expect - 1, expect)          # the float sum may reach capacity one cycle early
            assert float(a.count) == pytest.approx(59 / (expect - 0.5), abs=1.5)


@jax.jit
def _exec_trace(p, s):
    """60 frames of the executive with no crew input, recording what the events test reads."""
    def one(st, _):
        st = step(p, st, Inputs.none())
        return st, {"time_s": st.frame * p.dt_s, "imu.drift_theta_rad": st.imu.drift_angles_rad[0],
                    "psa.b320_3k2_reference": st.imu_out["psa.b320_3k2_reference"], "w": st.lem.omega_body_radps}
    return jax.lax.scan(one, s, None, length=60)[1]


def test_inserted_and_removed_by_events_mid_run_exactly_at_their_frames():
    """Through the scenario's [[events]] (sim/events.py): inserted at 1 s, removed at 2 s, the
    malfunctions act in exactly the frames between (the leaves are read from params each frame)."""
    d = sc.load("coast").model_dump()
    d["events"] = [
        {"at_s": 1.0, "insert": "imu-3k2-timing-loss"},
        {"at_s": 1.0, "insert": "imu-reference-loss-disturbance"},
        {"at_s": 1.0, "insert": "rcs-jet-03-stuck-on"},
        {"at_s": 2.0, "remove": "imu-3k2-timing-loss"},
        {"at_s": 2.0, "remove": "rcs-jet-03-stuck-on"},
    ]
    b = sc.build(sc.parse(d))
    assert float(b.params.dt_s) == 0.05
    tel = {k: np.asarray(v) for k, v in _exec_trace(b.params, b.state).items()}
    t = np.asarray(tel["time_s"])
    theta = np.asarray(tel["imu.drift_theta_rad"])
    want = RATE * np.clip(t - 1.0, 0.0, 1.0)                    # θ = θ̇₂ × (time with B320 lost)
    np.testing.assert_allclose(theta, want, rtol=1e-9, atol=1e-15)
    b320 = np.asarray(tel["psa.b320_3k2_reference"])
    np.testing.assert_array_equal(b320, np.where((t > 1.0 + 1e-9) & (t < 2.0 + 1e-9), 0.0, 1.0))
    w = tel["w"]
    pp, i0 = b.params.propulsion, int(np.argmin(np.abs(t - 1.0)))
    mp = mass_model.mass_properties(b.params.mass, b.state.lem.dps_propellant_kg, b.state.lem.aps_propellant_kg,
                                    b.state.lem.rcs_propellant_kg, 0.0)
    tau = np.cross(np.asarray(pp.rcs_jet_position_m[2]) - np.asarray(mp.cg_m),
                   float(pp.rcs_thrust_n) * np.asarray(pp.rcs_jet_direction[2]))
    dw = w[-1] - w[i0]
    want = np.linalg.inv(np.asarray(mp.inertia_kgm2)) @ tau * 1.0
    np.testing.assert_allclose(dw, want, rtol=0.02, atol=2e-2 * np.abs(want).max())   # ω×Iω over 1 s
    assert np.all(np.abs(w[:i0 + 1] - w[0]) <= 1e-12)                       # nothing before the frame
    i2 = int(np.argmin(np.abs(t - 2.0)))
    h = np.linalg.norm(w @ np.asarray(mp.inertia_kgm2).T, axis=-1)            # |I ω|, body axes
    np.testing.assert_allclose(h[i2:], h[-1], rtol=1e-6)                    # torque-free after the removal
    assert h[i2] > 0.99 * h[-1] and h[(i0 + i2) // 2] < 0.6 * h[-1]


def test_leaves_of_expands_vectors_into_element_slots():
    assert M.leaves_of("imu-reference-loss-disturbance") == {
        "imu.reference_loss_rates_radps[0]": RATE, "imu.reference_loss_rates_radps[1]": 0.0,
        "imu.reference_loss_rates_radps[2]": 0.0}
    assert M.leaves_of("rcs-jet-03-stuck-on") == {"propulsion.rcs_jet_stuck_on[2]": 1.0}
    with pytest.raises(KeyError, match="did you mean"):
        M.leaves_of("lr-fial")


def test_cli_lists_every_entry_and_filters():
    from typer.testing import CliRunner

    from lemsim.cli import app
    r = CliRunner().invoke(app, ["malfunctions"])
    assert r.exit_code == 0
    names = [line.split("\t")[0] for line in r.output.splitlines()]
    assert names == [m.name for m in M.MALFUNCTIONS]
    r = CliRunner().invoke(app, ["malfunctions", "lr-*"])
    assert [line.split("\t")[0] for line in r.output.splitlines()] == [m.name for m in M.MALFUNCTIONS
                                                                       if m.name.startswith("lr-")]
    assert CliRunner().invoke(app, ["malfunctions", "no-such-*"]).exit_code == 2


def test_every_entry_is_checked():
    """Runs last (pytest keeps file order): every catalogue entry had its effect checked above."""
    missing = sorted(set(M.BY_NAME) - CHECKED)
    assert not missing, f"entries without an effect check: {missing}"


def test_removing_one_of_two_malfunctions_that_share_a_leaf_keeps_the_other(built):
    """The CDU entries share their fail flag and offsets: with the inner CDU's cos loss and its
    read-counter failure both inserted, removing the read-counter failure keeps the cos loss's
    B52 and its offset π (restoring every leaf of the removed one would have cleared B52, and with
    it the cos loss, which acts only while B52 is 1: pgns/cdu.py); removing the cos loss too
    gives the scenario's values back."""
    p = built.params
    names = [m.name for m in M.MALFUNCTIONS]
    cos, counter = "cdu-inner-cos-loss", "cdu-inner-read-counter"
    assert cos in names and counter in names
    shared = set(M.leaves_of(cos)) & set(M.leaves_of(counter))
    assert "imu.cdu.b52_ig_cdu_fail" in shared
    q = M.insert(M.insert(p, cos), counter)
    r = M.remove(q, counter, p, still_inserted=[cos, counter])
    for slot, value in M.leaves_of(cos).items():
        assert float(M.get_path(r, slot)) == value, slot
    assert float(r.imu.cdu.b52_ig_cdu_fail) == 1.0
    assert float(r.imu.cdu.disturbance_offset_rad[0]) == pytest.approx(math.pi)
    back = M.remove(r, cos, p, still_inserted=[])
    for a, b in zip(jax.tree_util.tree_leaves(back), jax.tree_util.tree_leaves(p)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the leaves the removed one alone sets go back to the scenario's
    only = set(M.leaves_of(counter)) - shared
    for slot in only:
        assert float(M.get_path(r, slot)) == float(M.get_path(p, slot)), slot


def test_an_events_remove_of_one_of_malfunctions_sharing_a_leaf_keeps_the_latest_still_in():
    """Through the scenario's [[events]]: the inner CDU's fine error (offset 1°), then its coarse
    error (20°), then its read-counter failure share B52 and (the first two) the offset. Removing
    the counter failure keeps B52 and the coarse error's 20° (the latest inserted still in);
    removing the coarse error gives the fine error's 1° back; removing the fine error too gives the
    scenario's values; and a remove and an insert in one frame apply in table order."""
    fine, coarse, counter = "cdu-inner-fine-error", "cdu-inner-coarse-error", "cdu-inner-read-counter"
    off = "imu.cdu.disturbance_offset_rad[0]"
    assert M.leaves_of(fine)[off] == pytest.approx(math.radians(1.0))
    assert M.leaves_of(coarse)[off] == pytest.approx(math.radians(20.0))
    d = sc.load("coast").model_dump()
    d["events"] = [{"at_s": 1.0, "insert": fine}, {"at_s": 2.0, "insert": coarse}, {"at_s": 3.0, "insert": counter},
                   {"at_s": 4.0, "remove": counter}, {"at_s": 5.0, "remove": coarse}, {"at_s": 6.0, "remove": fine},
                   # one frame: the counter failure in, the fine error in again, then the counter out
                   {"at_s": 7.0, "insert": counter}, {"at_s": 7.0, "insert": fine}, {"at_s": 7.0, "remove": counter}]
    b = sc.build(sc.parse(d))
    p0 = b.params
    nominal_off, nominal_b52 = float(M.get_path(p0, off)), float(p0.imu.cdu.b52_ig_cdu_fail)
    assert nominal_b52 == 0.0
    table = p0.events
    advance = jax.jit(lambda sw, t: ev.advance(table, sw, t, {}))
    sw = b.state.switches
    want = {1.5: (1.0, M.leaves_of(fine)[off]), 2.5: (1.0, M.leaves_of(coarse)[off]),
            3.5: (1.0, M.leaves_of(coarse)[off]), 4.5: (1.0, M.leaves_of(coarse)[off]),
            5.5: (1.0, M.leaves_of(fine)[off]), 6.5: (nominal_b52, nominal_off),
            7.5: (1.0, M.leaves_of(fine)[off])}
    for t in np.arange(0.0, 8.0, 0.5):
        sw = advance(sw, jnp.asarray(t))
        if t in want:
            q = ev.effective_params(p0, sw)
            got = (float(q.imu.cdu.b52_ig_cdu_fail), float(M.get_path(q, off)))
            assert got == pytest.approx(want[t]), (t, got)
