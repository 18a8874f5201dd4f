"""One base frame of the simulator, ``step(params, state, inputs) -> state``, and telemetry.

Order within a frame (all subsystems see the state at the start of the frame, as the LMS's
frame-synchronous computer did):

1. commands — the scheduled burns (``sequencer``) unless the crew input is ``manual``; with an
   ``[lgc]`` section the LGC (``lgc/computer.py``: DAP every 0.1 s, navigation, landing radar,
   mixing and guidance every 2 s) runs first and, once guidance has started, its held throttle
   command replaces the sequencer's, its jet requests join the crew's and its trim command
   replaces the true-CG trim target (``p.lgc is None``: none of it is traced; ``enabled = 0``:
   every old path is selected with ``jnp.where``, bit-identical);
2. actuators — DPS throttle with its 0.2 s lag (the frame-mean thrust drives the dynamics),
   trim gimbal toward the CG, RCS pulses with the minimum pulse, staging;
3. true motion — one RK4 step of the 6-DOF equations (``vehicle.dynamics``) under the true
   gravity (``world.gravity``: point mass plus J2/C22 turning with the Moon, or spherical);
4. surface contact — touchdown detection; a landed vehicle turns with the Moon and stays put
   until the thrust along the local vertical exceeds its weight.

Slower subsystems (DAP, LGC) run on the integer frame counter (``frame % period == 0``) so the
same code runs under ``jit``, ``vmap`` and ``jacfwd``. With an LGC, the work of its sampling
frames — the radar readings, the contact light, the crew's entries and the 2-s cycle, which read
the state at the start of the frame — is the frame's first stage (``lgc_sampling``), and the rest
of the frame (``frame_rest``) takes what it produced (``Sampled``); ``step`` is the two, and
``advance`` runs many frames as segments from one sampling frame to the next, so the frames in
between carry no sampling branch.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from lemsim import frames
from lemsim.frames import lvlh_from_m
from lemsim.displays import visual
from lemsim.lgc import computer as lgc_computer
from lemsim.members import any_member, per_member
from lemsim.pgns.imu import ImuDrive, imu_state_channels, imu_update
from lemsim.numerics import first_order_response, matvec3, safe_norm
from lemsim.pytree import pytree_dataclass, replace, tree_where
from lemsim.sim import crew, events, mission, sensors, sequencer
from lemsim.sim.state import Inputs, SimParams, SimState, Touchdown, time_s
from lemsim.vehicle import dynamics
from lemsim.vehicle.csm import csm_attitude_channels, csm_point, csm_state_at
from lemsim.vehicle import mass as mass_model
from lemsim.vehicle import propulsion as prop
from lemsim.world.gravity import gravity_m
from lemsim.world.moon import latlon_from_s, moon_omega_m, s_from_m_at
from lemsim.world.terrain import altitude_above_terrain_m

#: within this height above the highest terrain point the contact test looks at the terrain
#: under the LEM (above it there can be no contact in the frame; docs/performance.md)
CONTACT_SEARCH_M = 50.0


def _mass(mass_p, s: SimState):
    """Mass properties of the state's propellant loads (``mass_p``: the parts or their table)."""
    return mass_model.mass_properties(mass_p, s.lem.dps_propellant_kg, s.lem.aps_propellant_kg,
                                      s.lem.rcs_propellant_kg, s.staged)


@pytree_dataclass
class Sampled:
    """What the sampling stage (:func:`lgc_sampling`) hands the rest of its frame (:func:`frame_rest`)."""

    done: jax.Array          # 1: the stage ran for this frame (its time skip and events are taken)
    sample: jax.Array        # 1: the LGC sampled its hardware and ran its 2-s cycle (the LGC enabled)
    contact: jax.Array       # the contact light it read
    antenna_cmd: jax.Array   # the landing-radar antenna position the LGC commanded before its cycle


def not_sampled() -> Sampled:
    """A frame the sampling stage did not run in."""
    z = jnp.zeros(())
    return Sampled(done=z, sample=z, contact=z, antenna_cmd=z)


def step(p: SimParams, s: SimState, u: Inputs) -> SimState:
    """Advance the simulator by one base frame ``p.dt_s``: with an ``[lgc]`` section the sampling
    stage (:func:`lgc_sampling`, a real branch only in the LGC's sampling frames), then the rest
    of the frame (:func:`frame_rest`)."""
    if p.lgc is None:
        return frame_rest(p, s, u, None)
    s, sampled = lgc_sampling(p, s)
    return frame_rest(p, s, u, sampled)


def _frame_start(p: SimParams, s: SimState, taken=None):
    """The start of a frame: the mission's time skip, then the events whose trigger holds (every
    subsystem then sees the slot values in force, sim/events.py), unless ``taken`` (the sampling
    stage took both for this frame; ``None``: no stage ran). Returns (params in force, state,
    clock, switches)."""
    if p.mission is not None:                   # static: a whole mission (sim/mission.py)
        s = mission.time_skip(p, s, time_s(p, s), True if taken is None else ~taken)
    t = time_s(p, s)
    sw = s.switches
    if p.events is not None:                    # static: the scenario has events
        used = events.channels_used(p.events)
        chv = {}
        if used:
            tel = telemetry(p, s)
            chv = {c: tel[c] for c in used}
        advanced = events.advance(p.events, sw, t, chv)
        sw = advanced if taken is None else tree_where(taken, sw, advanced)
        p = events.effective_params(p, sw)
    return p, s, t, sw


def lgc_sampling(p: SimParams, s: SimState):
    """The first stage of a frame with an LGC. In its sampling frames (``frame % round(2 s/dt) ==
    0``) the frame's start (:func:`_frame_start`), the truth turned into what the LGC's hardware
    delivers at a sample — the landing-radar reading (and the rendezvous radar's drive and reading),
    the contact light, the crew's entries — and the LGC's 2-s cycle on it, kept in the state;
    other frames: the state unchanged. Returns (state, :class:`Sampled`)."""
    period = lgc_computer.lgc_period_frames(p.dt_s, s.frame.dtype)
    return jax.lax.cond(s.frame % period == 0, lambda x: _sampling(p, x), lambda x: (x, not_sampled()), s)


def _sampling(p: SimParams, s: SimState):
    p, s, t, sw = _frame_start(p, s)
    dt = p.dt_s
    mp0 = _mass(mass_model.mass_table(p.mass), s)
    g0 = frames.quat_to_dcm(s.lem.attitude_q)
    a_sm0 = s_from_m_at(p.moon, t)
    sample = p.lgc.enabled > 0.5
    antenna_cmd = lgc_computer.lr_antenna_command(s.lgc)
    ss = sensors.landing_radar_read(p.landing_radar, s.sensors, sample, s.key, s.frame, s.lem.position_m,
                                    s.lem.velocity_mps, g0, a_sm0, moon_omega_m(p.moon), p.terrain, antenna_cmd)
    contact = jax.lax.cond(
        sample, lambda _: sensors.lunar_contact(
            altitude_above_terrain_m(p.terrain, a_sm0 @ (s.lem.position_m - g0.T @ mp0.cg_m))),
        lambda _: jnp.zeros(()), None)
    crew_state = jax.lax.cond(
        sample, lambda c: crew.crew_enter(p.crew, c, t, s.lem.position_m, g0, a_sm0, s.lgc.guidance.phase, contact),
        lambda c: c, s.crew)
    if p.rendezvous_radar is not None:          # static: the rendezvous radar's reading at the sample
        csm_r0, csm_v0 = _csm_transponder(p, s, t)
        ss = _rr_drive(p, s, ss, g0, csm_r0, csm_v0)
        ss = sensors.rendezvous_radar_read(p.rendezvous_radar, ss, sample, s.key, s.frame, s.lem.position_m,
                                           s.lem.velocity_mps, g0, csm_r0, csm_v0)
    sampled = Sampled(done=jnp.ones(()), sample=sample.astype(jnp.float64), contact=contact,
                      antenna_cmd=antenna_cmd)
    s = replace(s, switches=sw, sensors=ss, crew=crew_state)
    inputs = _lgc_inputs(p, s, sw, t, sampled, antenna_cmd)
    lgc = lgc_computer.lgc_cycle_stage(p.lgc, s.lgc, inputs, s.frame, dt, s.refsmmat, sample)
    return replace(s, lgc=lgc), sampled


def _csm_transponder(p: SimParams, s: SimState, t):
    """The CSM's transponder (CSM-3; the CSM's centre without [csm.attitude]) at time ``t``."""
    csm_r0, csm_v0 = csm_state_at(s.csm, t - s.csm.time_since_epoch_s, p.mu_m3ps2)
    return csm_point(s.csm.attitude, csm_r0, csm_v0, s.csm.attitude.transponder_body_m)


def _rr_drive(p: SimParams, s: SimState, ss, g0, csm_r0, csm_v0):
    """The rendezvous radar antenna's frame toward the LGC's designate (every frame)."""
    rr_cmd = s.lgc.rendezvous.rr_cmd_rad
    return sensors.rendezvous_radar_drive(p.rendezvous_radar, ss, s.lem.position_m, s.lem.velocity_mps, g0,
                                          csm_r0, csm_v0, rr_cmd[0], rr_cmd[1], p.dt_s)


def _lgc_inputs(p: SimParams, s: SimState, sw, t, sampled: Sampled, antenna_cmd):
    """The LGC's hardware inputs of the frame (sim/sensors.py): the radar readings (fresh in a
    sampling frame), the crew's controls with the events' crew inputs (the click counts in
    sampling frames only), the counters, discretes and clock."""
    read = sampled.sample > 0.5
    lr_reading = sensors.lr_lgc_reading(p.landing_radar, s.sensors.lr, antenna_cmd, sampled.sample)
    crew_in = crew.crew_inputs(s.crew)
    crew_in = dataclasses.replace(
        crew_in, engine_stop=jnp.maximum(crew_in.engine_stop, events.crew_input(p, sw, "engine_stop")),
        rod_mode=jnp.maximum(crew_in.rod_mode, events.crew_input(p, sw, "rod_mode")),
        rod_clicks=crew_in.rod_clicks + jnp.where(read, events.crew_input(p, sw, "rod_clicks"), 0.0),
        lpd_clicks=jnp.where(read, events.crew_input(p, sw, "lpd_clicks"), 0.0),
        attitude_hold=events.crew_input(p, sw, "attitude_hold"),
        aca_rate_radps=jnp.stack([events.crew_input(p, sw, f"aca_rate_{a}_degps") for a in "xyz"]) * (jnp.pi / 180.0),
        ttca=jnp.stack([events.crew_input(p, sw, f"ttca_{a}") for a in "xyz"]),
        abort=jnp.maximum(crew_in.abort, events.crew_input(p, sw, "abort")),
        abort_stage=jnp.maximum(crew_in.abort_stage, events.crew_input(p, sw, "abort_stage")))
    rr_reading = None
    if p.rendezvous_radar is not None:
        rr_reading = sensors.rr_lgc_reading(s.sensors.rr, sampled.sample)
    return sensors.lgc_inputs(t, s.imu.pipa.counts, s.imu.cdu_counts, lr_reading, crew_in, s.imu_out,
                              sampled.contact, rr_reading)


def frame_rest(p: SimParams, s: SimState, u: Inputs, sampled: Sampled | None) -> SimState:
    """The frame after its sampling stage (``sampled``; ``None`` without an LGC)."""
    taken = None if sampled is None else sampled.done > 0.5
    p, s, t, sw = _frame_start(p, s, taken)
    dt = p.dt_s
    pp = p.propulsion

    # 1. commands
    seq_dps, seq_thr, seq_aps, seq_rcs_x, _ = sequencer.commands(p.sequencer, s.sequencer, t)
    mtab = mass_model.mass_table(p.mass)        # once per frame for its six mass-property calls
    mp0 = _mass(mtab, s)
    lgc_state = s.lgc
    sensors_state, crew_state = s.sensors, s.crew
    if p.lgc is not None:                       # static: the scenario has an [lgc] section
        # 1a. the hardware's inputs (read in the sampling stage where it ran, else held)
        g0 = frames.quat_to_dcm(s.lem.attitude_q)
        a_sm0 = s_from_m_at(p.moon, t)
        sample = sampled.sample > 0.5
        antenna_cmd = jnp.where(taken, sampled.antenna_cmd, lgc_computer.lr_antenna_command(s.lgc))
        if p.rendezvous_radar is not None:      # static: the antenna drives every frame
            driven = _rr_drive(p, s, s.sensors, g0, *_csm_transponder(p, s, t))
            sensors_state = replace(s.sensors, rr_state=tree_where(taken, s.sensors.rr_state, driven.rr_state))
            s = replace(s, sensors=sensors_state)
        inputs = _lgc_inputs(p, s, sw, t, sampled, antenna_cmd)
        sw = events.clear_crew_clicks(p, sw, sample)
        # 1b. the LGC's frame after its cycle (DAP every 0.1 s) on the frame counter
        lgc_state = lgc_computer.lgc_after_cycle(p.lgc, s.lgc, inputs, s.frame, dt, s.refsmmat, sample,
                                                 antenna_cmd)
        # 1c. the crew reads the displays the cycle just updated (decisions for the next cycle)
        crew_state = jax.lax.cond(
            sample, lambda c: crew.crew_observe(p.crew, c, t, s.lem.position_m, g0, a_sm0,
                                                p.terrain.reference_radius_m, lgc_state.lpd_angle_rad,
                                                lgc_state.lpd_azimuth_rad, lgc_state.guidance.phase,
                                                lgc_state.altitude_m, lgc_state.altitude_rate_mps,
                                                lgc_state.rod_active),
            lambda c: c, crew_state)
        lgc_on = (p.lgc.enabled > 0.5) & (lgc_state.dps_control > 0.5)
        seq_dps = jnp.where(lgc_on, lgc_state.engine_on * (1.0 - s.landed), seq_dps)
        seq_thr = jnp.where(lgc_on, lgc_state.throttle_cmd, seq_thr)
        # the ascent program (lift-off, ABORT STAGE): its APS command and the staging it fires
        lgc_en0 = p.lgc.enabled > 0.5
        seq_aps = jnp.maximum(seq_aps, jnp.where(lgc_en0, lgc_state.aps_cmd, 0.0))
        lgc_stage = jnp.where(lgc_en0, lgc_state.stage_cmd, 0.0)
    else:
        lgc_stage = jnp.zeros(())
    # no DAP (no LGC, or [lgc] enabled = false): the crew's attitude and translation controllers
    # fire the jets directly
    direct_rcs = prop.rcs_direct_requests(
        pp, jnp.stack([events.crew_input(p, sw, f"aca_rate_{a}_degps") for a in "xyz"]) / crew.ACA_FULL_RATE_DEGPS,
        jnp.stack([events.crew_input(p, sw, f"ttca_{a}") for a in "xyz"]), dt)
    # the crew's throttle in manual, ENGINE STOP and STAGE (event-driven crew inputs)
    seq_thr = jnp.where(events.crew_input(p, sw, "throttle_manual") > 0.5, events.crew_input(p, sw, "throttle"),
                        seq_thr)
    seq_dps = seq_dps * (1.0 - events.crew_input(p, sw, "engine_stop"))
    manual = u.manual > 0.5
    dps_on = jnp.where(manual, u.dps_on, seq_dps)
    thr_cmd = jnp.where(manual, u.dps_throttle, seq_thr)
    aps_on = prop.aps_firing(pp, jnp.where(manual, u.aps_on, seq_aps))
    staged = jnp.maximum(s.staged, jnp.maximum(jnp.maximum(u.stage, events.crew_input(p, sw, "stage")),
                                               jnp.maximum(lgc_stage, sequencer.stage_now(p.sequencer, t))))
    # staging: the descent stage stays where it is; the state's position is the CG's, so it moves
    # to the ascent stage's CG (and the landed hold point with it)
    new_stage = (staged > 0.5) & (s.staged < 0.5)
    mp_st = _mass(mtab, replace(s, staged=staged))
    g_st = frames.quat_to_dcm(s.lem.attitude_q)
    shift_m = jnp.where(new_stage, matvec3(g_st.T, mp_st.cg_m - mp0.cg_m), 0.0)
    omega_m0 = matvec3(g_st.T, s.lem.omega_body_radps)
    s = replace(s, lem=replace(s.lem, position_m=s.lem.position_m + shift_m,
                               velocity_mps=s.lem.velocity_mps + jnp.cross(omega_m0, shift_m)),
                touchdown=replace(s.touchdown, position_s_m=s.touchdown.position_s_m
                                  + matvec3(s_from_m_at(p.moon, t), shift_m)))
    mp0 = mp_st

    # 2. actuators
    thr_cmd = prop.dps_throttle_limit(pp, thr_cmd)
    target = prop.dps_target_throttle(pp, dps_on, thr_cmd, staged)     # with the DPS malfunctions
    throttle_end, throttle_mean = first_order_response(s.dps_throttle, target, dt, pp.dps_lag_s)
    trim_target = prop.dps_trim_command(pp, mp0.cg_m)
    rcs_request = jnp.maximum(u.rcs_request_s, direct_rcs)
    if p.lgc is not None:
        lgc_en = p.lgc.enabled > 0.5
        trim_target = jnp.where(lgc_en, lgc_state.gimbal_cmd_rad, trim_target)
        # the larger request; at a tie (both 0) the LGC's, whose derivative passes zero on-times (DAP-9)
        rcs_request = jnp.where(lgc_en, jnp.where(lgc_state.jets_s >= u.rcs_request_s, lgc_state.jets_s,
                                                  u.rcs_request_s), rcs_request)
    gimbal = jnp.where(p.dps_trim_enabled > 0.5,
                       prop.dps_gimbal_response(pp, s.dps_gimbal_rad, trim_target, dt),
                       s.dps_gimbal_rad)
    request = prop.rcs_pulse_on_times(pp, rcs_request)
    # a new request, or none with nothing left (the same 0, with the request's derivative: DAP-9)
    left = jnp.where((request > 0.0) | (s.rcs_on_time_left_s <= 0.0), request, s.rcs_on_time_left_s)
    plus_x = (pp.rcs_jet_direction[:, 0] > 0.5) * seq_rcs_x * dt
    left = jnp.where(plus_x > left, plus_x, left)       # max; at a tie the DAP's derivative
    on_time = jnp.minimum(left, dt)
    duty = prop.rcs_duty(pp, on_time / dt)          # failed-off and stuck-on jets
    aps_end, aps_mean = prop.aps_thrust_response(pp, s.aps_thrust, aps_on * staged, dt)
    controls = dynamics.Controls(dps_thrust_fraction=throttle_mean, dps_gimbal_rad=gimbal,
                                 aps_on=aps_mean, rcs_duty=duty, staged=staged)

    # 3. true motion
    held = prop.held_forces(pp, throttle_mean, gimbal, aps_mean, duty, staged)
    force_b = prop.engine_sums(held)[0]           # the frame's body-axis force (no point needed)
    lem = dynamics.rk4_step(s.lem, controls, mtab, pp, p.gravity, dt, p.moon, t, held=held, frame_mass=mp0)
    mp1 = mass_model.mass_properties(mtab, lem.dps_propellant_kg, lem.aps_propellant_kg,
                                     lem.rcs_propellant_kg, staged)
    dv_frame = safe_norm(force_b) * dt / (0.5 * (mp0.mass_kg + mp1.mass_kg))   # (its derivative 0 when coasting)

    # 4. surface contact
    t1 = t + dt
    w_m = moon_omega_m(p.moon)
    g = frames.quat_to_dcm(lem.attitude_q)
    r_o = lem.position_m - g.T @ mp1.cg_m
    r_o_norm = jnp.linalg.norm(r_o)
    up = r_o / r_o_norm
    # the terrain under the LEM (and the Moon's orientation it needs) only where some member is
    # within CONTACT_SEARCH_M of the highest terrain point (members.any_member); higher, the
    # altitude only decides that there is no contact, and its lower bound above that point does
    altitude_bound = r_o_norm - p.terrain.reference_radius_m - jnp.max(p.terrain.heights_m)
    altitude = jax.lax.cond(
        any_member(altitude_bound < CONTACT_SEARCH_M),
        lambda _: altitude_above_terrain_m(p.terrain, s_from_m_at(p.moon, t1) @ r_o),
        lambda _: altitude_bound, None)
    v_rel = lem.velocity_mps - jnp.cross(w_m, lem.position_m)
    v_up = jnp.dot(v_rel, up)
    was_landed = s.landed > 0.5
    contact = (altitude <= 0.0) & ~was_landed

    def _liftoff(_):                            # on the surface: the thrust lifts the LEM off its weight
        a_sm = s_from_m_at(p.moon, t1)
        thrust_up = jnp.dot(g.T @ force_b, up)
        weight = -mp1.mass_kg * jnp.dot(gravity_m(p.gravity, r_o, a_sm), up)
        return was_landed & (thrust_up > weight)

    # the rare parts of the contact test run only where some member needs them (members.any_member)
    liftoff = jax.lax.cond(any_member(was_landed), _liftoff, lambda _: jnp.zeros((), bool), None)
    landed = jnp.where(contact, 1.0, jnp.where(liftoff, 0.0, s.landed))

    td = s.touchdown
    # the contact instant within the frame, from the end-of-frame altitude and surface-relative
    # velocity (linear): τ = h/ḣ before the frame's end (clipped to the frame), and the contact
    # point that far back along the velocity, on the surface — continuous (and differentiable)
    # in every parameter across a change of the contact frame
    def _touchdown(td):
        a_sm = s_from_m_at(p.moon, t1)
        v_up_safe = jnp.where(v_up < -1e-9, v_up, -1e-9)
        tau = jnp.clip(altitude / v_up_safe, 0.0, dt)
        pos_contact_s = a_sm @ (lem.position_m - v_rel * tau - (altitude - v_up * tau) * up)
        new_td = Touchdown(
            time_s=t1 - tau,
            vertical_speed_mps=-v_up,
            horizontal_speed_mps=jnp.linalg.norm(v_rel - v_up * up),
            tilt_rad=jnp.arccos(jnp.clip(jnp.dot(g[0], up), -1.0, 1.0)),
            position_s_m=pos_contact_s,
            body_from_s=g @ a_sm.T,
        )
        return tree_where(contact, new_td, td)

    td = jax.lax.cond(any_member(contact), _touchdown, lambda td: td, td)
    hold = landed > 0.5

    def _held(lem):                             # landed: at rest on the surface where it touched down
        a_sm = s_from_m_at(p.moon, t1)
        pos_held, vel_held, q_held, w_held = dynamics.at_rest_on_the_moon(td.position_s_m, td.body_from_s, a_sm, w_m)
        return dynamics.RigidState(
            position_m=jnp.where(hold, pos_held, lem.position_m),
            velocity_mps=jnp.where(hold, vel_held, lem.velocity_mps),
            attitude_q=jnp.where(hold, q_held, lem.attitude_q),
            omega_body_radps=jnp.where(hold, w_held, lem.omega_body_radps),
            dps_propellant_kg=lem.dps_propellant_kg,
            aps_propellant_kg=lem.aps_propellant_kg,
            rcs_propellant_kg=lem.rcs_propellant_kg,
        ), jnp.where(hold, frames.quat_to_dcm(q_held), g)   # the attitude matrix of the new quaternion

    lem, g1 = jax.lax.cond(any_member(hold), _held, lambda lem: (lem, g), lem)

    # 5. the IMU (sheet L) senses the true motion at the end of the frame (attitude g1)
    r1 = lem.position_m
    flying_sf_b = force_b / mp1.mass_kg

    def _on_surface(_):                         # at rest: the surface's reaction to gravity and the Moon's turn
        a_sm = s_from_m_at(p.moon, t1)
        surface_sf_m = jnp.cross(w_m, jnp.cross(w_m, r1)) - gravity_m(p.gravity, r1, a_sm)
        return jnp.where(hold, g1 @ surface_sf_m, flying_sf_b)

    specific_force_b = jax.lax.cond(any_member(hold), _on_surface, lambda _: flying_sf_b, None)
    drive = ImuDrive(body_from_m=g1, desired_from_m=s.refsmmat, omega_body_radps=lem.omega_body_radps,
                     omega_dot_body_radps2=(lem.omega_body_radps - s.lem.omega_body_radps) / dt,
                     specific_force_body_mps2=specific_force_b, time_s=t1, cg_position_body_m=mp1.cg_m)
    imu_state, imu_out = imu_update(p.imu, s.imu, drive, u.imu, dt, state_channels=False)   # (formed with a record)

    return SimState(
        frame=s.frame + 1,
        lem=lem,
        dps_on=dps_on,
        dps_throttle=throttle_end,
        dps_throttle_command=thr_cmd,
        dps_gimbal_rad=gimbal,
        aps_on=aps_on * staged,
        aps_thrust=aps_end,
        rcs_on_time_left_s=left - on_time,
        rcs_duty=duty,
        staged=staged,
        landed=landed,
        touchdown=td,
        delta_v_mps=s.delta_v_mps + dv_frame,
        sequencer=sequencer.advance(p.sequencer, s.sequencer, t, dv_frame),
        csm=s.csm,
        refsmmat=s.refsmmat,
        imu=imu_state,
        imu_out=imu_out,
        lgc=lgc_state,
        sensors=sensors_state,
        crew=crew_state,
        key=s.key,
        switches=sw,
        mission=s.mission,
    )


def advance(p: SimParams, s: SimState, u: Inputs, frames, go=True, members=None) -> SimState:
    """``frames`` base frames from ``s`` (an integer, traced or not): ``step`` that many times;
    none where ``go`` is false (an unbatched boolean: a run that has ended, ``sim.run``).
    With an ``[lgc]`` section the frames run in segments from one LGC sampling frame to the next:
    the sampling stage once (:func:`lgc_sampling`), then :func:`frame_rest` for each frame, the
    first with the stage's :class:`Sampled` — so 39 frames of 40 carry none of the sampling
    branches or the copies XLA makes for their idle sides. The values are those of ``step``.
    ``members``: a batch's (params axes, state axes) (``sim.run.batch_axes``): the loops run over
    the batch, each frame's stages vmapped over its members (``lemsim.members.per_member``)."""
    step_, sampling_, rest_ = step, lgc_sampling, frame_rest
    if members is not None:
        pa, sa = members
        step_ = per_member(step, (pa, sa, None), sa)
        sampling_ = per_member(lgc_sampling, (pa, sa), (sa, 0))
        rest_ = per_member(frame_rest, (pa, sa, None, 0), sa)
    if p.lgc is None:
        return jax.lax.fori_loop(0, jnp.where(go, frames, 0), lambda _, st: step_(p, st, u), s)
    period = lgc_computer.lgc_period_frames(p.dt_s, s.frame.dtype)
    end = jnp.where(go, s.frame + frames, s.frame)

    def segment(st):
        st, sampled = sampling_(p, st)
        first = st.frame
        upto = jnp.minimum((first // period + 1) * period, end)     # the next sampling frame
        return jax.lax.fori_loop(first, upto, lambda i, x: rest_(
            p, x, u, tree_where(i == first, sampled, not_sampled())), st)

    return jax.lax.while_loop(lambda st: st.frame < end, segment, s)


def telemetry(p: SimParams, s: SimState) -> dict:
    """Every core channel of ``sim.telemetry.CORE_CHANNELS`` at the end of the frame."""
    p = events.effective_params(p, s.switches)
    t = time_s(p, s)
    mp = _mass(p.mass, s)
    g = frames.quat_to_dcm(s.lem.attitude_q)
    r, v = s.lem.position_m, s.lem.velocity_mps
    r_o = r - g.T @ mp.cg_m
    up = r_o / jnp.linalg.norm(r_o)
    w_m = moon_omega_m(p.moon)
    v_rel = v - jnp.cross(w_m, r)
    v_up = jnp.dot(v_rel, up)
    a_sm = s_from_m_at(p.moon, t)
    lat, lon, _ = latlon_from_s(a_sm @ r)
    pitch, yaw, roll = frames.dcm_to_euler(g @ lvlh_from_m(r, v).T, "YZX")
    pp = p.propulsion
    csm_r, csm_v = csm_state_at(s.csm, t - s.csm.time_since_epoch_s, p.mu_m3ps2)
    deg = 180.0 / jnp.pi
    out = {
        "time_s": t,
        "frame": s.frame,
        "true.altitude_m": altitude_above_terrain_m(p.terrain, a_sm @ r_o),
        "true.altitude_rate_mps": v_up,
        "true.inertial_speed_mps": jnp.linalg.norm(v),
        "true.horizontal_speed_mps": jnp.linalg.norm(v_rel - v_up * up),
        "true.latitude_deg": lat * deg,
        "true.longitude_deg": lon * deg,
        "true.pitch_deg": pitch * deg,
        "true.yaw_deg": yaw * deg,
        "true.roll_deg": roll * deg,
        "true.tilt_deg": jnp.arccos(jnp.clip(jnp.dot(g[0], up), -1.0, 1.0)) * deg,
        "true.mass_kg": mp.mass_kg,
        "true.delta_v_mps": s.delta_v_mps,
        "true.landed": s.landed,
        "dps.throttle": s.dps_throttle,
        "dps.throttle_command": s.dps_throttle_command * s.dps_on,
        "dps.thrust_n": s.dps_throttle * pp.dps_rated_thrust_n,
        "dps.gimbal_pitch_deg": s.dps_gimbal_rad[0] * deg,
        "dps.gimbal_roll_deg": s.dps_gimbal_rad[1] * deg,
        "dps.propellant_kg": s.lem.dps_propellant_kg,
        "aps.on": s.aps_on,
        "aps.propellant_kg": s.lem.aps_propellant_kg,
        "aps.thrust_n": s.aps_thrust * pp.aps_thrust_n,
        "rcs.propellant_kg": s.lem.rcs_propellant_kg,
        "rcs.jets_firing": jnp.sum(s.rcs_duty > 0.0).astype(jnp.float64),
        "seq.active_burn": sequencer.commands(p.sequencer, s.sequencer, t)[4].astype(jnp.float64),
        "csm.range_m": jnp.linalg.norm(csm_r - r),
        "sim.events_fired": events.fired_total(s.switches),
        **mission.mission_channels(s),
        **csm_attitude_channels(s.csm.attitude, csm_r, csm_v, r),
    }
    for i, a in enumerate("xyz"):
        out[f"true.position_{a}_m"] = r[i]
        out[f"true.velocity_{a}_mps"] = v[i]
        out[f"true.body_rate_{a}_degps"] = s.lem.omega_body_radps[i] * deg
        out[f"true.cg_{a}_m"] = mp.cg_m[i]
        out[f"csm.position_{a}_m"] = csm_r[i]
        out[f"csm.velocity_{a}_mps"] = csm_v[i]
    for i, a in enumerate("wxyz"):
        out[f"true.attitude_q_{a}"] = s.lem.attitude_q[i]
    out.update(sorted({**s.imu_out, **imu_state_channels(p.imu, s.imu)}.items()))   # a jitted dict's order
    if s.lgc is not None:
        out.update(lgc_computer.lgc_channels(s.lgc))
        out["lr.slant_range_m"] = s.sensors.lr.slant_range_m
        out["lr.altitude_m"] = s.sensors.lr.altitude_m
        for i, a in enumerate("xyz"):
            out[f"lr.velocity_{a}_mps"] = s.sensors.lr.velocity_antenna_mps[i]
        site_g, _ = lgc_computer.dg.site_at(s.lgc.guidance, t)
        started = s.lgc.guidance.phase > 0.0
        # the guidance site is in the axes of the REFSMMAT the landing was flown on (a mission's
        # time skip puts the ascent's in force: sim/mission.py)
        refsmmat_landing = s.refsmmat if s.mission is None else s.mission.landing_refsmmat
        site_s = jnp.where(started, a_sm @ (refsmmat_landing.T @ site_g), p.lgc.site_s)
        slat, slon, _ = latlon_from_s(site_s)
        out["lgc.site_latitude_deg"] = slat * deg
        out["lgc.site_longitude_deg"] = slon * deg
    else:
        z = jnp.zeros(())
        out.update({c[0]: z for c in lgc_computer.LGC_CHANNELS})
    out.update(_rendezvous_telemetry(p, s, t, r, v, csm_r, csm_v))
    if p.visual is not None:                    # sheet J drives, at record time only
        out.update(visual.visual_outputs(p.visual, t, r, v, g, mp.cg_m, out["true.altitude_m"], a_sm,
                                         csm_r, csm_v))
    else:
        z = jnp.zeros(())
        out.update({c[0]: z for c in visual.VIS_CHANNELS})
    return out


def _rendezvous_telemetry(p: SimParams, s: SimState, t, r, v, csm_r, csm_v) -> dict:
    """``rr.*`` (the radar's last reading) and ``rdv.*`` (program 3, with the estimate errors:
    the LGC's state vector carried from its time to the record time on the LGC's gravity, minus
    the truth, in platform axes); zeros without them."""
    from lemsim.lgc import rendezvous as rdv
    from lemsim.lgc.navigation import lgc_gravity
    from lemsim.sensors.rendezvous_radar import RR_CHANNELS, rr_channels
    out = {}
    if s.sensors is not None and s.sensors.rr is not None:
        out.update(rr_channels(s.sensors.rr))
    else:
        out.update({c[0]: jnp.zeros(()) for c in RR_CHANNELS})
    if s.lgc is None or s.lgc.rendezvous is None:
        out.update({c[0]: jnp.zeros(()) for c in rdv.RDV_CHANNELS})
        return out
    nav = s.lgc.nav
    h = t - nav.time_s
    g = lgc_gravity(p.lgc.nav, nav.position_m)
    r_est = nav.position_m + nav.velocity_mps * h + 0.5 * g * h * h
    v_est = nav.velocity_mps + g * h
    c = s.refsmmat
    e_r = c @ (r_est - r)
    e_v = c @ (v_est - v)
    rho = c @ (csm_r - r)
    rho_dot = c @ (csm_v - v)
    rng = jnp.linalg.norm(rho)
    ae = frames.los_azimuth_elevation(rho)
    deg = 180.0 / jnp.pi
    for i, a in enumerate("xyz"):
        out[f"rdv.error_position_{a}_m"] = e_r[i]
        out[f"rdv.error_velocity_{a}_mps"] = e_v[i]
    out["rdv.lgc_range_m"] = jnp.linalg.norm(csm_r - r_est)
    out["rdv.range_rate_mps"] = jnp.dot(rho, rho_dot) / rng
    out["rdv.los_azimuth_deg"] = ae[0] * deg
    out["rdv.los_elevation_deg"] = ae[1] * deg
    out.update(rdv.rendezvous_channels(s.lgc.rendezvous))
    return out
