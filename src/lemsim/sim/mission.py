"""The whole LEM mission in one run: the surface stay skipped forward in time.

A mission run (the ``mission`` scenario, its ``[mission]`` section) flies PDI → touchdown →
lift-off → insertion → rendezvous → station-keeping with the LGC switching programs on its own
(``lgc/surface.py``: the descent program ends at touchdown, program 2's pre-launch plans the
lift-off in the launch window; program 3 starts after the cut-off). Flying a 21-hour stay frame
by frame would cost 1.5 million frames of a LEM at rest, so the executive skips it: once the LEM
is landed and the LGC has planned its lift-off t_LO, one frame (``time_skip``, called at the
top of ``sim/step.step``) moves the clock on by

    Δt = ⌊(t_LO − t_lead − t) / T_LGC⌋ T_LGC                                          (SKIP-1)

(t_lead = ``lead_s`` of flown surface time before lift-off, T_LGC the 2-s LGC cycle, so every
cycle keeps its place on the clock's grid); the simulated time is
``frame · dt + time_offset_s`` (``sim/state.time_s``). In that frame, before anything else runs:

* (SKIP-2) the landed LEM is carried with the Moon's rotation — at rest in the Moon-fixed frame:
  position A(t+Δt)ᵀ p_S, velocity ω_M × r, attitude (C_BS A(t+Δt)), body rate C ω_M, from the
  frozen touchdown record (p_S, C_BS), the same expressions the surface contact uses every frame
  (``sim/step.py`` step 4). Exact: the Moon-fixed position is unchanged to rounding.
* (SKIP-3) the CSM needs nothing: its state is the two-body solution from its epoch at the
  absolute time (``vehicle/csm.py``), so after the skip it is where Kepler puts it, exactly.
* (SKIP-4) the platform is realigned (the stay's P57 alignments): the IMU is re-initialised on
  the LGC's ascent REFSMMAT of its pre-launch (N-PL10; with ``realign_to_ascent`` 0, on the
  REFSMMAT in force), with the residual misalignment ``realign_misalignment_rad`` (θ, ψ, φ about
  platform Y, Z, X, as the scenarios' initial misalignment); the REFSMMAT (``SimState.refsmmat``,
  the LGC's) becomes that one.
* (SKIP-5) the LGC follows: its clock is the executive's; its surface state vector (SFC-2) is
  carried with its own Moon model, r ← A_L(t+Δt)ᵀ A_L(t) r, v = ω_L × r, its navigation time
  moves by Δt, its PIPA reference becomes the new counters, and the DAP holds the attitude it
  now reads (CDUs and the new REFSMMAT).

What is not exact, by choice: nothing of the IMU's own history over the stay is simulated (gyro
drift, temperature, noise: the realignment resets the platform, its error is the residual
misalignment given); the crew, the radar sensors and the RCS are idle over the stay (no
propellant is used, no alarms can come up); the true gravity field does not matter to a LEM held
on the surface. ``run.duration_s`` counts flown time: the run ends ``Δt`` later on the clock.

Pure jnp under ``lax.cond`` on the trigger; jit- and vmap-safe (the offset is a state leaf, so
members of a batch may skip at different frames).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from lemsim import frames
from lemsim.lgc import computer as lgc_computer
from lemsim.lgc.autopilot import dap_initial
from lemsim.lgc.navigation import lgc_body_from_m, lgc_gravity
from lemsim.lgc.surface import PROGRAM_ASCENT
from lemsim.numerics import matvec3
from lemsim.pgns.cdu import counts_to_angle
from lemsim.pgns.imu import ImuCommands, ImuDrive, euler_dcm, imu_initial_state, imu_update
from lemsim.pytree import pytree_dataclass, replace
from lemsim.vehicle import dynamics
from lemsim.vehicle import mass as mass_model
from lemsim.world.gravity import gravity_m
from lemsim.world.moon import moon_omega_m, s_from_m_at

Array = jnp.ndarray


def _f(x):
    return jnp.asarray(x, dtype=jnp.float64)


@pytree_dataclass
class MissionParams:
    """The surface stay's time skip (array leaves): ``skip_enabled`` 0/1; ``lead_s`` the flown
    surface time left before the planned lift-off (t_lead of SKIP-1); ``min_skip_s`` the
    shortest skip made; ``realign_to_ascent`` 1: the platform is realigned on the ascent
    REFSMMAT (SKIP-4); ``realign_misalignment_rad`` (3,) its residual error."""

    skip_enabled: Array
    lead_s: Array
    min_skip_s: Array
    realign_to_ascent: Array
    realign_misalignment_rad: Array

    @classmethod
    def default(cls) -> "MissionParams":
        return cls(skip_enabled=_f(1.0), lead_s=_f(60.0), min_skip_s=_f(60.0), realign_to_ascent=_f(1.0),
                   realign_misalignment_rad=jnp.zeros(3))


@pytree_dataclass
class MissionState:
    """The clock offset (``time_offset_s``: skipped time so far), whether the skip was made,
    when (``skip_start_s``: the clock before it, NaN: not yet) and how long (``skip_s``), and the
    REFSMMAT the landing was flown on (``landing_refsmmat``: the one in force before the
    realignment; the descent guidance's site is in its axes)."""

    time_offset_s: Array
    skipped: Array
    skip_start_s: Array
    skip_s: Array
    landing_refsmmat: Array

    @classmethod
    def initial(cls, refsmmat) -> "MissionState":
        return cls(time_offset_s=_f(0.0), skipped=_f(0.0), skip_start_s=_f(jnp.nan), skip_s=_f(0.0),
                   landing_refsmmat=_f(refsmmat))


def skip_length_s(lead_s, cycle_s, liftoff_s, t_s):
    """(SKIP-1) The skip: the clock to ``lead_s`` before the lift-off, in whole LGC cycles."""
    return jnp.floor((liftoff_s - lead_s - t_s) / cycle_s) * cycle_s


def landed_state_at(p, s, t_s):
    """(SKIP-2) The landed LEM at time ``t_s``: at rest in the Moon-fixed frame (the touchdown
    record's position and attitude in S axes), as ``sim/step.py`` holds it."""
    pos, vel, q, w = dynamics.at_rest_on_the_moon(s.touchdown.position_s_m, s.touchdown.body_from_s,
                                                  s_from_m_at(p.moon, t_s), moon_omega_m(p.moon))
    return replace(s.lem, position_m=pos, velocity_mps=vel, attitude_q=q, omega_body_radps=w)


def _skip(p, s, t0, dt_skip):
    t1 = t0 + dt_skip
    mp = p.mission
    lem = landed_state_at(p, s, t1)
    # SKIP-4: the platform realigned, on the ascent REFSMMAT (N-PL10) where the pre-launch made one
    ascent_ref = s.lgc.ascent.prelaunch.refsmmat
    use = (mp.realign_to_ascent > 0.5) & jnp.all(jnp.isfinite(ascent_ref))
    refsmmat = jnp.where(use, ascent_ref, s.refsmmat)
    g1 = frames.quat_to_dcm(lem.attitude_q)
    a_sm = s_from_m_at(p.moon, t1)
    w_m = moon_omega_m(p.moon)
    mass = mass_model.mass_properties(p.mass, lem.dps_propellant_kg, lem.aps_propellant_kg, lem.rcs_propellant_kg,
                                      s.staged)
    sf_m = jnp.cross(w_m, jnp.cross(w_m, lem.position_m)) - gravity_m(p.gravity, lem.position_m, a_sm)
    mis = euler_dcm(mp.realign_misalignment_rad)
    drive = ImuDrive(body_from_m=g1, desired_from_m=mis @ refsmmat, omega_body_radps=lem.omega_body_radps,
                     omega_dot_body_radps2=jnp.zeros(3), specific_force_body_mps2=matvec3(g1, sf_m),
                     time_s=t1, cg_position_body_m=mass.cg_m)
    imu = replace(imu_initial_state(p.imu, drive, key=s.imu.key), platform_from_desired=mis)
    _, imu_out = imu_update(p.imu, imu, replace(drive, desired_from_m=refsmmat), ImuCommands.default(), _f(1e-6),
                            state_channels=False)
    # SKIP-5: the LGC's surface state vector on its own Moon model, its clock, PIPA reference, DAP
    lp, ls = p.lgc, s.lgc
    turn = s_from_m_at(lp.moon, t1).T @ s_from_m_at(lp.moon, t0)
    r = turn @ ls.nav.position_m
    nav = replace(ls.nav, position_m=r, velocity_mps=jnp.cross(moon_omega_m(lp.moon), r),
                  gravity_mps2=lgc_gravity(lp.nav, r), time_s=ls.nav.time_s + dt_skip,
                  pipa_counts=imu.pipa.counts, delta_v_mps=jnp.zeros(3))
    att = lgc_body_from_m(counts_to_angle(imu.cdu_counts), refsmmat)
    ls = replace(ls, nav=nav, att_cmd_body_from_m=att, dap=dap_initial(att))
    ms = replace(s.mission, time_offset_s=s.mission.time_offset_s + dt_skip, skipped=_f(1.0), skip_start_s=t0,
                 skip_s=dt_skip, landing_refsmmat=s.refsmmat)
    return replace(s, lem=lem, refsmmat=refsmmat, imu=imu, imu_out=imu_out, lgc=ls, mission=ms)


def time_skip(p, s, t_s, allowed=True):
    """The time skip's frame (SKIP-1 … SKIP-5) when it is due, else ``s`` unchanged: once, with
    the LEM landed, the LGC in program 2 before ignition with its lift-off planned, and a skip of
    at least ``min_skip_s``. ``t_s`` the clock at the start of the frame; ``allowed`` false where
    the frame's skip was already taken (``sim.step``'s sampling stage)."""
    mp = p.mission
    ls = s.lgc
    cycle = lgc_computer.lgc_period_frames(p.dt_s, s.frame.dtype).astype(jnp.float64) * p.dt_s
    t_lo = ls.ascent.planned_liftoff_s
    dt_skip = skip_length_s(mp.lead_s, cycle, jnp.where(jnp.isfinite(t_lo), t_lo, t_s), t_s)
    due = ((mp.skip_enabled > 0.5) & (s.mission.skipped < 0.5) & (s.landed > 0.5) & (ls.program == PROGRAM_ASCENT)
           & (ls.ascent.phase < 0.5) & jnp.isfinite(t_lo) & (dt_skip >= mp.min_skip_s) & allowed)
    return jax.lax.cond(due, lambda x: _skip(p, x, t_s, dt_skip), lambda x: x, s)


def mission_channels(s) -> dict:
    """Telemetry of the time skip (``mission.*``; MISSION_CHANNELS lists them)."""
    if s.mission is None:
        z = jnp.zeros(())
        return {c[0]: z for c in MISSION_CHANNELS}
    return {"mission.time_skipped_s": s.mission.time_offset_s, "mission.skipped": s.mission.skipped}


#: (name, unit, frame, description) of :func:`mission_channels`
MISSION_CHANNELS: list[tuple[str, str, str, str]] = [
    ("mission.time_skipped_s", "s", "-", "Surface-stay time skipped so far (the clock is frame · dt plus this; "
                                         "sim/mission.py SKIP-1)."),
    ("mission.skipped", "1", "-", "1 once the surface stay has been skipped forward to just before lift-off."),
]
