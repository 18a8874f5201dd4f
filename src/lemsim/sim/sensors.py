"""The executive's sensor stage: the truth turned into what the LM's hardware delivers.

Once a frame, before the LGC runs, :func:`lgc_inputs` fills :class:`lemsim.lgc.hardware.LgcInputs`
from the true state: the PIPA and CDU counters and the discretes of sheet L (already in the IMU
state), the clock, the crew's switches (``sim/crew.py``) and — at the LGC's radar sampling
instants — one landing-radar reading measured from the true position, velocity and attitude over
the true terrain (``sensors/landing_radar.py``, LR-1…LR-7) with the antenna where the LGC last
commanded it. The full reading (with its truth-side diagnostics) is kept in ``SensorState`` for
telemetry; the LGC receives only the :class:`LrReading` part.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from lemsim.lgc.hardware import CrewInputs, Discretes, LgcInputs, LrReading, RrLgcReading
from lemsim.pytree import pytree_dataclass, replace
from lemsim.sensors.rendezvous_radar import RrCommand, RrParams, RrReading, RrState, antenna_drive, radar_reading
from lemsim.sensors.landing_radar import (LandingRadarParams, LrMeasurement, antenna_position_actual,
                                          landing_radar_measure)

Array = jnp.ndarray


@pytree_dataclass
class SensorState:
    """The last landing-radar measurement (all fields, for telemetry) and, with a rendezvous
    radar, its antenna state and last reading."""

    lr: LrMeasurement
    rr_state: RrState | None = None
    rr: RrReading | None = None


def rr_reading_initial() -> RrReading:
    z = jnp.zeros(())
    return RrReading(range_m=z, range_rate_mps=z, shaft_rad=z, trunnion_rad=z, range_counts=z,
                     range_rate_counts=z, shaft_counts=z, trunnion_counts=z, data_good=z, signal=z, in_beam=z,
                     los_clear=z, true_range_m=z, true_range_rate_mps=z, true_shaft_rad=z, true_trunnion_rad=z,
                     off_boresight_rad=z, los_body=jnp.array([0.0, 0.0, 1.0]))


def sensor_initial(rendezvous_radar: bool = False) -> SensorState:
    z = jnp.zeros(())
    rr = dict(rr_state=RrState.initial(), rr=rr_reading_initial()) if rendezvous_radar else {}
    return SensorState(**rr, lr=LrMeasurement(
        slant_range_m=z, altitude_m=z, velocity_antenna_mps=jnp.zeros(3), altitude_good=z, velocity_good=z,
        velocity_beam_ranges_m=jnp.full(3, jnp.inf), true_slant_range_m=jnp.asarray(jnp.inf),
        incidence_rad=jnp.zeros(4), beam_speeds_mps=jnp.zeros(3), body_from_antenna=jnp.eye(3)))


def rendezvous_radar_stage(rr_p: RrParams, ss: SensorState, sample, key, frame, lem_r, lem_v, body_from_m,
                           csm_r, csm_v, shaft_cmd_rad, trunnion_cmd_rad, dt_frame):
    """Every frame the rendezvous radar's antenna drive (RR-3, RR-4) runs for the frame's
    ``dt_frame`` toward the LGC's designate (auto-track on: it tracks the CSM while it has signal),
    as the antenna's own tracking loop runs continuously; at the LGC's sampling frames
    (``sample``) it takes one reading (RR-5, RR-6) from the true LEM and CSM states, else the
    last one is held. Driving the antenna only at the 2-s samples would lose the CSM in any turn
    faster than half the beam width per sample (0.9°/s): the rendezvous turns at 3°/s.
    Returns (SensorState, RrLgcReading for the LGC): :func:`rendezvous_radar_drive`, then
    :func:`rendezvous_radar_read`."""
    ss = rendezvous_radar_drive(rr_p, ss, lem_r, lem_v, body_from_m, csm_r, csm_v, shaft_cmd_rad, trunnion_cmd_rad,
                                dt_frame)
    ss = rendezvous_radar_read(rr_p, ss, sample, key, frame, lem_r, lem_v, body_from_m, csm_r, csm_v)
    return ss, rr_lgc_reading(ss.rr, sample)


def rendezvous_radar_drive(rr_p: RrParams, ss: SensorState, lem_r, lem_v, body_from_m, csm_r, csm_v,
                           shaft_cmd_rad, trunnion_cmd_rad, dt_frame) -> SensorState:
    """The antenna drive's frame (RR-3, RR-4) toward the LGC's designate, auto-track on."""
    cmd = RrCommand(auto_track=jnp.ones(()), shaft_rad=shaft_cmd_rad, trunnion_rad=trunnion_cmd_rad,
                    slew_high=jnp.ones(()))
    return replace(ss, rr_state=antenna_drive(rr_p, ss.rr_state, lem_r, lem_v, body_from_m, csm_r, csm_v, cmd,
                                              dt_frame))


def rendezvous_radar_read(rr_p: RrParams, ss: SensorState, sample, key, frame, lem_r, lem_v, body_from_m,
                          csm_r, csm_v) -> SensorState:
    """One reading (RR-5, RR-6) from the antenna as driven when ``sample``, else the last one held."""
    rr_key = jax.random.key_data(jax.random.fold_in(jax.random.wrap_key_data(key), 0x52520))
    st = ss.rr_state
    m = jax.lax.cond(sample, lambda _: radar_reading(rr_p, st, rr_key, frame, lem_r, lem_v, body_from_m, csm_r, csm_v),
                     lambda _: ss.rr, None)
    return replace(ss, rr=m)


def rr_lgc_reading(m: RrReading, fresh) -> RrLgcReading:
    """The part of a rendezvous-radar reading the LGC receives (its counts' values, the CDU
    angles and data good); ``fresh`` 1 in the frames the LGC samples it."""
    return RrLgcReading(range_m=m.range_m, range_rate_mps=m.range_rate_mps, shaft_rad=m.shaft_rad,
                        trunnion_rad=m.trunnion_rad, data_good=m.data_good,
                        fresh=jnp.asarray(fresh).astype(jnp.float64))


#: The LM's footpad probes: 67 in (1.70 m) below the footpads; their touch lights CONTACT.
PROBE_LENGTH_M = 67.0 * 0.0254


def lunar_contact(footpad_altitude_m, probe_length_m=PROBE_LENGTH_M):
    """The contact-light discrete: 1 once a probe reaches the surface (footpads within the
    probe length of it)."""
    return (footpad_altitude_m <= probe_length_m).astype(jnp.float64)


def discretes_from_imu(imu_out: dict, contact) -> Discretes:
    """B330, B60, B18, B5, B323, B336 and the gimbal-lock warning from the IMU's outputs of the last
    frame, and the contact light."""
    return Discretes(imu_fail=imu_out["psa.b330_fim"], cdu_fail=imu_out["cdu.b60_iss_cdu_fail"],
                     pipa_fail=imu_out["pipa.b18_fail"], gimbal_lock=imu_out["imu.gimbal_lock_warning"],
                     lunar_contact=contact, temp_out_of_limits=imu_out["imu.b5_temp_out_of_limits"],
                     imu_operate=imu_out["psa.b323_operate_28vdc"], imu_caged=imu_out["imu.b336_cage"])


def landing_radar_read(lr_p: LandingRadarParams, ss: SensorState, sample, key, frame, position_m,
                       velocity_mps, body_from_m, s_from_m, omega_moon_m, terrain, antenna_position) -> SensorState:
    """The landing radar's measurement from the true state when ``sample``, else the last one held;
    ``antenna_position`` the LGC's command (a stuck antenna stays at 1)."""
    antenna_position = antenna_position_actual(lr_p, antenna_position)

    def measure(_):
        return landing_radar_measure(lr_p, jax.random.fold_in(jax.random.wrap_key_data(key), frame),
                                     position_m, velocity_mps, body_from_m, s_from_m, omega_moon_m, terrain,
                                     antenna_position)

    return replace(ss, lr=jax.lax.cond(sample, measure, lambda _: ss.lr, None))


def lr_lgc_reading(lr_p: LandingRadarParams, m: LrMeasurement, antenna_position, fresh) -> LrReading:
    """The part of a landing-radar measurement the LGC receives (slant range, beam velocity,
    data good, antenna position: ``antenna_position`` the LGC's command, a stuck antenna at 1);
    ``fresh`` 1 in the frames the LGC samples it."""
    return LrReading(slant_range_m=m.slant_range_m, velocity_antenna_mps=m.velocity_antenna_mps,
                     altitude_good=m.altitude_good, velocity_good=m.velocity_good,
                     antenna_position=jnp.asarray(antenna_position_actual(lr_p, antenna_position), jnp.float64),
                     fresh=jnp.asarray(fresh).astype(jnp.float64))


def lgc_inputs(time_s, pipa_counts, cdu_counts, lr: LrReading, crew: CrewInputs, imu_out: dict,
               contact, rr: RrLgcReading | None = None) -> LgcInputs:
    """Assemble the LGC's hardware inputs for this frame."""
    return LgcInputs(time_s=jnp.asarray(time_s, jnp.float64), pipa_counts=pipa_counts, cdu_counts=cdu_counts,
                     lr=lr, crew=crew, discretes=discretes_from_imu(imu_out, contact), rr=rr)
