"""The LGC behind its hardware interface (issue 8): the computer cannot be handed the truth.

The computer's entry point takes one input bundle, :class:`lemsim.lgc.hardware.LgcInputs`, whose
leaves are exactly the hardware the real LGC read: the clock, the PIPA and CDU counters, the
landing-radar reading with its data-good bits, the crew's switches and the IMU discretes. A
truth field added to it (a position, an attitude, a mass, the Moon) fails the first test; a
truth argument added to the computer's functions fails the second. The third shows that the
LGC acts on what its hardware says, not on the truth: a landing-radar reading that disagrees
with the truth moves the LGC's altitude by the disagreement.
"""

import dataclasses
import inspect

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lemsim.lgc import computer
from lemsim.lgc.hardware import CrewInputs, Discretes, LgcInputs, LrReading, RrLgcReading

HARDWARE_LEAVES = {
    "time_s", "pipa_counts", "cdu_counts",
    "lr.slant_range_m", "lr.velocity_antenna_mps", "lr.altitude_good", "lr.velocity_good",
    "lr.antenna_position", "lr.fresh",
    "crew.redesignate", "crew.window_angle_rad", "crew.roll_bias_rad", "crew.rod_mode", "crew.rod_clicks",
    "crew.engine_stop", "crew.lpd_clicks", "crew.attitude_hold", "crew.aca_rate_radps", "crew.ttca",
    "crew.abort", "crew.abort_stage", "crew.lr_permit",
    "discretes.imu_fail", "discretes.cdu_fail", "discretes.pipa_fail", "discretes.gimbal_lock",
    "discretes.lunar_contact", "discretes.temp_out_of_limits", "discretes.imu_operate", "discretes.imu_caged",
    "rr.range_m", "rr.range_rate_mps", "rr.shaft_rad", "rr.trunnion_rad", "rr.data_good", "rr.fresh",
}


def _leaf_paths(cls, prefix=""):
    out = set()
    for f in dataclasses.fields(cls):
        t = f.type if not isinstance(f.type, str) else {"LrReading": LrReading, "CrewInputs": CrewInputs,
                                                           "Discretes": Discretes,
                                                           "RrLgcReading | None": RrLgcReading}.get(f.type)
        if dataclasses.is_dataclass(t):
            out |= _leaf_paths(t, prefix + f.name + ".")
        else:
            out.add(prefix + f.name)
    return out


def test_the_computer_input_type_holds_only_hardware():
    assert _leaf_paths(LgcInputs) == HARDWARE_LEAVES


def test_the_computer_functions_take_no_truth():
    truthy = ("truth", "position", "velocity", "attitude", "body_from_m", "mass", "inertia", "cg", "terrain",
              "s_from_m", "omega_moon", "key")
    for fn in (computer.lgc_frame, computer.lgc_cycle_stage, computer.lgc_after_cycle, computer._lgc_cycle,
               computer._doi_frame, computer._dap_cycle,
               computer._ascent_cycle, computer._ascent_frame, computer._rendezvous_cycle,
               computer._rendezvous_dap):
        names = list(inspect.signature(fn).parameters)
        assert not [n for n in names if any(t in n for t in truthy)], (fn.__name__, names)
    assert list(inspect.signature(computer.lgc_frame).parameters) == ["p", "ls", "inp", "frame", "dt", "refsmmat"]


def test_the_lgc_mixes_the_altitude_the_radar_reports_not_the_truth():
    """Two LGC cycles from one memory, one with the radar reporting a slant range 100 m longer:
    ΔH = h_LR − h_IMU is the footprint's height below the LGC's sphere, computed here from the
    LGC's CDU attitude and the beam geometry; the truth (50,000 ft) plays no part."""
    from lemsim.sim import scenario
    from lemsim.lgc.navigation import lgc_body_from_m
    from lemsim.pgns.cdu import counts_to_angle
    from lemsim.sensors.landing_radar import body_from_antenna
    from lemsim.lgc.mixing import altitude_weight

    built = scenario.build(scenario.load("descent"))
    p, s = built.params, built.state
    ls = s.lgc
    # put the LGC at 8,000 m with mixing on (phase 1, radar in position 1)
    r = ls.nav.position_m
    up = r / jnp.linalg.norm(r)
    r8 = up * (p.lgc.nav.site_radius_m + 8000.0)
    ls = dataclasses.replace(ls, nav=dataclasses.replace(ls.nav, position_m=r8),
                             guidance=dataclasses.replace(ls.guidance, phase=jnp.asarray(1.0), tgo0_s=jnp.asarray(300.0)))
    g_est = lgc_body_from_m(counts_to_angle(s.imu.cdu_counts), s.refsmmat)
    beam_m = g_est.T @ body_from_antenna(p.lgc.lr, 1.0) @ p.lgc.lr.altimeter_beam_antenna
    # slant range to the LGC's sphere R_M along the beam (law of cosines, written here)
    R = float(p.lgc.nav.moon_radius_m)
    rn, bn = np.asarray(r8), np.asarray(beam_m)
    rb = float(rn @ bn)
    slant = -rb - np.sqrt(rb * rb - (float(rn @ rn) - R * R))
    foot = rn + (slant + 100.0) * bn
    dh_expected = R - float(np.linalg.norm(foot))          # the reported surface 100 m farther

    def cycle(extra):
        lr = LrReading(slant_range_m=jnp.asarray(slant + extra), velocity_antenna_mps=jnp.zeros(3),
                       altitude_good=jnp.asarray(1.0), velocity_good=jnp.asarray(0.0),
                       antenna_position=jnp.asarray(1.0), fresh=jnp.asarray(1.0))
        inp = LgcInputs(time_s=jnp.asarray(0.0), pipa_counts=s.imu.pipa.counts, cdu_counts=s.imu.cdu_counts,
                        lr=lr, crew=CrewInputs.none(), discretes=Discretes.none())
        out = jax.jit(computer._lgc_cycle)(p.lgc, ls, inp, s.refsmmat, jnp.asarray(0, jnp.int64), jnp.asarray(2.0))
        return float(out.delta_h_m), float(out.w_h)

    dh0, wh = cycle(0.0)
    dh1, _ = cycle(100.0)
    # the truth is at 50,000 ft; the LGC believes 8,000 m and the radar agrees with it: ΔH = 0
    assert abs(dh0) < 1e-6, dh0
    assert abs(dh1 - dh_expected) < 1e-6, (dh1, dh_expected)
    assert dh_expected > 50.0                  # a longer range: the LEM is higher than the LGC thinks
    assert abs(wh - float(altitude_weight(8000.0, p.lgc.mixing))) < 1e-12


def test_the_lgc_books_a_burn_that_cut_off_between_its_cycles():
    """The LGC's mass bookkeeping (issue 8): a cycle books its sensed ΔV to the engine commanded
    on in some frame since the last cycle, by the rocket equation m e^(−ΔV/V_e). An APS cut-off
    1 s after a cycle leaves the command 0 at the next one, but the frames before it latched the
    burn: the cycle still books the ΔV (the command alone would have dropped 1 s of thrust and the
    tail-off, ≈ 0.2 % of the mass), and starts the next interval's latch from 0."""
    p = computer.LgcParams.default()
    r = np.array([float(p.nav.site_radius_m) + 18_000.0, 0.0, 0.0])
    v = np.array([0.0, 1670.0, 2.0])
    eye = np.eye(3)
    ls = computer.lgc_initial(p, r, v, eye, jnp.zeros(3), eye, 2700.0)
    ls = dataclasses.replace(ls, aps_cmd=jnp.asarray(1.0), stage_cmd=jnp.asarray(1.0))
    frame = jax.jit(lambda ls_, k: computer.lgc_frame(p, ls_, LgcInputs(
        time_s=k * 0.05, pipa_counts=jnp.zeros(3), cdu_counts=jnp.zeros(3), lr=LrReading.none(),
        crew=CrewInputs.none(), discretes=Discretes.none()), k, 0.05, jnp.eye(3)))
    ls = frame(ls, jnp.asarray(1, jnp.int64))                       # a frame between cycles, APS on
    assert float(ls.aps_burned) == 1.0 and float(ls.dps_burned) == 0.0
    ls = dataclasses.replace(ls, aps_cmd=jnp.asarray(0.0))          # cut off 1 s later
    ls = frame(ls, jnp.asarray(21, jnp.int64))
    assert float(ls.aps_burned) == 1.0                              # held until the cycle books it
    dv = 1.2 * 15_570.0 / 2700.0                                    # 1 s of APS and its tail-off
    counts = jnp.array([round(dv / float(p.nav.pulse_mps)), 0.0, 0.0])
    inp = LgcInputs(time_s=jnp.asarray(2.0), pipa_counts=counts, cdu_counts=jnp.zeros(3), lr=LrReading.none(),
                    crew=CrewInputs.none(), discretes=Discretes.none())
    out = jax.jit(computer._lgc_cycle)(p, ls, inp, jnp.eye(3), jnp.asarray(40, jnp.int64), jnp.asarray(2.0))
    dv_counted = float(counts[0]) * float(p.nav.pulse_mps)
    expected = 2700.0 * np.exp(-dv_counted / float(p.ascent.aps_exhaust_velocity_mps))
    assert float(out.mass_kg) == pytest.approx(expected, rel=1e-12) and 2700.0 - expected > 5.0
    assert float(out.aps_burned) == 0.0 and float(out.dps_burned) == 0.0
