"""The LGC in the executive loop: DAP every 0.1 s, navigation / LR / mixing / guidance every 2 s.

This module wires the pure pieces of :mod:`lemsim.lgc` and :mod:`lemsim.sensors` together into
one function, :func:`lgc_frame`, that ``sim/step.py`` calls once per base frame. Nothing here
adds physics; the equations are in the modules it calls (sheet M guidance ``M-PDn`` in
``lgc/descent.py``, navigation ``NAV-n``, mixing ``MX-n``, the DAP ``DAP-n``, the landing radar
``LR-n``). Order inside a frame (the state at the start of the frame, as every subsystem sees):

LGC cycle (``frame % lgc_period == 0``, 2 s):

1. navigation: ``nav_update`` from the cumulative PIPA counts and the REFSMMAT (NAV-2…4);
2. landing radar: the reading the radar delivered this frame (``LgcInputs.lr``; the sensor
   stage measured it with the antenna where the LGC commands it: position 1 until the visibility
   phase — the high gate — then position 2, LR-1…7);
3. mixing (MX-1…5, or the flown program's MX-6, MX-7 after the crew's V57): the LGC's altitude from the LR slant range through its own attitude
   (CDUs + REFSMMAT) and position, the LR velocity likewise; corrections applied (NAV-6);
4. guidance: DPS ignition and the PDI initialisation (regula falsi, M-PD4: "t counted from the
   instant of the powered maneuver") at the first cycle at or after ``pdi_time_s``, then
   ``guidance_cycle`` (M-PD1…9) steering from ignition; for the first ``trim_s`` (26 s) the
   throttle is held at the trim position (10 %) whatever guidance asks — the guidance falls
   behind and asks for more than the full-throttle thrust, so the DPS stays at the FTP until
   the demand falls into the throttleable range; the throttle command and the commanded
   attitude are held until the next cycle; engine off at touchdown;
5. crew inputs (``sim/crew.py`` fills them from what the crew sees): a landing-point-designator
   entry (M-PD10: the LGC designates the new site from its own position and CDU attitude), the
   crew's roll bias about the thrust axis (added to the attitude command and flown by the
   DAP), and the rate-of-descent mode and clicks (DAP-7);
6. mass bookkeeping: the pad-loaded mass decremented by the rocket equation on the sensed
   PIPA ΔV of the cycle while the DPS is commanded on, m ← m exp(−|ΔV|/v_e), and at each DAP
   cycle by the RCS jet on-times it commanded; the CG and inertia for the DAP from that mass
   through the LGC's copy of the mass model.

DAP cycle (``frame % dap_period == 0``, 0.1 s): the rate estimate from the CDU attitude every
cycle (DAP-6), then attitude control to the held command (DAP-1…4) and the trim command
through the estimated CG (DAP-5).

The LGC sees only its hardware (:class:`lemsim.lgc.hardware.LgcInputs`: PIPA and CDU counts,
landing-radar readings with their data-good bits, discretes, the clock, crew inputs), its
erasable memory (:class:`LgcState`) and its pad loads (:class:`LgcParams`: its own Moon model,
mass model, radar geometry, targets). It never receives the true state, mass or Moon. Before
PDI the DAP holds the attitude the LGC had at the start.

Everything is branch-free over traced values (``jnp.where`` / ``lax.cond`` on the integer frame
counter): jit-, vmap- and (through the cycle functions) jacfwd-safe. With ``enabled = 0`` the
outputs are not used by the executive (``sim/step.py`` selects the old paths with
``jnp.where``), so the run is bit-identical to one without an LGC.

Program selector: ``LgcParams.program`` is the program loaded at the start; the program
running is carried in ``LgcState.program`` (an array leaf, equal to the pad load unless the
surface sequence of ``lgc/surface.py`` is loaded, which switches 0 → 2 at touchdown for a whole
mission in one run). The DOI program (1) is selected for a whole run only: its per-frame work is
branched on the pad load, so the branch stays a real one under vmap. Programs: 0 powered
descent (above), 1 Hohmann descent orbit
insertion (``lgc/descent_insertion.py``, DOI-1…6): the descent guidance is not started; every
2-s cycle (after navigation) V̄_G and b̄ are formed from the LGC state vector and the thrust
direction commanded to the DAP; every base frame the throttle schedule, ignition at
``doi.ignition_time_s`` and the cut-off test on the PIPA-propagated V̄_G. While the DOI burn is
on, ``lgc.phase`` reads 0.5 (``descent_insertion.PHASE_DOI_BURN``), 0 before ignition and after
cut-off. The executive hands the DPS to the LGC while ``LgcState.dps_control`` is 1 (from the
ignition of either program on).

Program 2, powered ascent from the surface (sheet N, ``lgc/ascent.py``; pad loads ``ascent``):
at the first 2-s cycle at or after ``ascent.ignition_time_s`` the LGC fires the staging and
turns the APS on (``stage_cmd``, ``aps_cmd``; the executive leaves the descent stage on the
surface), its mass estimate becomes the ascent stage's pad load (then the rocket equation on the
sensed ΔV with the APS exhaust velocity), and each cycle after navigation runs
:func:`lemsim.lgc.ascent.ascent_guidance`: vertical rise, V̄_G and T_GO (N-41), mode (b)
insertion targets or mode (a) Lambert to the CSM at T_I (``ascent.mode``), the N-50 steering as
a thrust attitude for the DAP, the (T_GO)min hold and the cut-off scheduled T_E early
(N-47, N-51), sent in the base frame it falls in (:func:`_ascent_frame`). The DAP flies the
ascent stage with the jets alone, its CG and inertia from the staged mass model. Aborts: in the
descent program, during powered descent, the crew's ABORT (``CrewInputs.abort``) starts the same
guidance at once on the DPS at the FTP, ABORT STAGE (``abort_stage``; also after an ABORT)
stages and burns the APS; the descent guidance stops (``lgc.phase`` keeps the phase it was in).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from lemsim import frames
from lemsim.lgc import alarms as al
from lemsim.lgc import ascent as asc_g
from lemsim.lgc import descent as dg
from lemsim.lgc import descent_flown as df
from lemsim.lgc import descent_insertion as di
from lemsim.lgc import rendezvous as rdv
from lemsim.lgc import surface as sfc
from lemsim.lgc.autopilot import (DapParams, DapState, RodState, dap_initial, dap_rate_estimate, jet_tables,
                                  dap_update, rod_initial, rod_throttle, rod_update, dap_channels,
                                  translation_jets)
from lemsim.members import any_member
from lemsim.numerics import first_order_response, value_with_derivative
from lemsim.pgns.imu import frame_rotation
from lemsim.lgc import hardware as hw
from lemsim.lgc.hardware import LgcInputs
from lemsim.lgc.mixing import MixingParams, MixingState, initial_mixing_state, mixing_step
from lemsim.lgc.navigation import (NavParams, NavState, apply_lr_corrections, lgc_body_from_m,
                                   lgc_gravity, lr_altitude_lgc, lr_velocity_lgc, nav_displays,
                                   nav_initial, nav_update, pipa_delta_v_m)
from lemsim.vehicle.mass import MassParams, mass_properties, mass_table
from lemsim.units import LB
from lemsim.vehicle.propulsion import PropulsionParams
from lemsim.world.moon import ROTATION_RATE_RADPS, MoonRotation, moon_omega_m, s_from_m_at
from lemsim.pgns.cdu import counts_to_angle
from lemsim.pytree import pytree_dataclass, replace, tree_where
from lemsim.sensors.landing_radar import LandingRadarParams, body_from_antenna

Array = jnp.ndarray

LGC_CYCLE_S = 2.0


def _f(x):
    return jnp.asarray(x, dtype=jnp.float64)


@pytree_dataclass
class LgcParams:
    """The LGC's program data, pad loads and switches (all array leaves).

    ``enabled`` 0/1 (0: the executive runs as without an LGC); ``pdi_time_s`` the DPS ignition
    of the powered descent, made only inside the PDI window (M-PF, the seed's
    (f_PF)min ≤ f ≤ (f_PF)max, f the LEM's central angle uprange of the platform X axis; the
    seed gives no values: ``pdi_window_min_rad`` 13° — below it the linear law asks for more than
    the full-throttle thrust, docs/descent_derivation.md §4 —, ``pdi_window_max_rad`` 20°,
    chosen); a due ignition past (f_PF)min is refused and ``cannot_land`` set; ``trim_s`` / ``trim_throttle`` the ignition trim period at low
    throttle before the full-throttle position (Apollo 11: 26 s at 10 %, ../shared/REFERENCES.md);
    ``site_s`` / ``downrange_s`` the landing site (m, selenographic) and the approach direction at
    the site (unit, S); ``lr_enabled`` 0/1 (0: radar data not used); ``program`` 0 powered
    descent, 1 Hohmann descent insertion (targets in ``doi``). Pad loads: ``moon`` the LGC's
    model of the Moon's orientation (where the site is in inertial space), ``mass`` its copy of
    the vehicle mass model and ``aps_propellant_kg`` / ``rcs_propellant_kg`` the loads it assumes
    (CG and inertia for the DAP from its own mass estimate), ``dps_exhaust_velocity_mps`` for
    the mass bookkeeping (2,955.9 m/s [LGC]) and ``rcs_flow_kgps`` one jet's flow (100 lbf at
    Isp 277 s: 0.1637 kg/s; the DAP's own jet on-times are counted), ``lr`` its copy of the landing-radar geometry
    (antenna tilts and beam directions; the hardware radar's own parameters are
    ``SimParams.landing_radar``). ``guidance_law`` 0 sheet M's linear law (``descent``), 1 the flown
    quadratic law (``descent_flown``, pad load ``flown``). ``seed_start_at_throttle_up`` 1: sheet M's
    law re-initialises its (T_GO)_0 and C_i at the end of the trim period (default 0: at ignition
    only; docs/descent_derivation.md §10).
    """

    enabled: Array
    pdi_time_s: Array
    pdi_window_min_rad: Array
    pdi_window_max_rad: Array
    trim_s: Array
    trim_throttle: Array
    site_s: Array
    downrange_s: Array
    lr_enabled: Array
    program: Array
    dps_exhaust_velocity_mps: Array
    rcs_flow_kgps: Array
    aps_propellant_kg: Array
    rcs_propellant_kg: Array
    moon: MoonRotation
    mass: MassParams
    lpd_click_rad: Array           # one landing-point-designator click (2°, see lpd_clicks)
    guidance_law: Array            # 0 sheet M's linear law (default), 1 the flown law (descent_flown)
    flown: df.FlownPadLoad         # the flown law's pad load (Apollo 11)
    doi: di.DoiParams
    ascent: asc_g.AscentParams     # the ascent program's pad loads (program 2, and the aborts)
    nav: NavParams
    targets: dg.DescentTargets
    mixing: MixingParams
    dap: DapParams
    lr: LandingRadarParams
    alarms: al.AlarmParams         # program alarms, lamps and the reactions to failures (lgc/alarms.py)
    # sheet M's law: 1 = its (T_GO)_0 and C_i are re-initialised at throttle-up, the end of the
    # trim period (the seed's "t counted from the instant of powered maneuver" read as the
    # full-thrust maneuver); 0 (default) = at ignition only (docs/descent_derivation.md §10)
    seed_start_at_throttle_up: Array = dataclasses.field(default_factory=lambda: _f(0.0))
    rendezvous: rdv.RendezvousParams | None = None  # program 3 (lgc/rendezvous.py); None: not loaded
    surface: sfc.SurfaceParams | None = None  # touchdown to lift-off (lgc/surface.py); None: not loaded

    @classmethod
    def disabled(cls, moon: MoonRotation | None = None) -> "LgcParams":
        return cls.default(enabled=0.0, moon=moon)

    @classmethod
    def default(cls, enabled=1.0, site_s=(1.0, 0.0, 0.0), downrange_s=(0.0, 0.0, 1.0),
                moon: MoonRotation | None = None) -> "LgcParams":
        # vertical descent at 2 ft/s (the seed leaves the rate open; Apollo 11 touched down at
        # ≈ 1.7 ft/s): 3 ft/s plus the navigation's ḣ error left no margin on the 1 m/s limit
        targets = dg.default_descent_targets(sink_rate_fps=2.0)
        # engine off on the crew's ENGINE STOP after the contact light (sim/crew.py), not on the
        # LGC's own altitude, which is a metre or two off below the radar's 50 ft floor
        targets = replace(targets, contact_altitude_m=_f(-jnp.inf))
        if moon is None:
            moon = MoonRotation(s_from_m0=jnp.eye(3), omega_s_radps=_f([0.0, 0.0, ROTATION_RATE_RADPS]))
        mass = MassParams.default()
        prop = PropulsionParams.default()            # the jets' thrust and Isp as pad-loaded
        return cls(enabled=_f(enabled), pdi_time_s=_f(0.0), trim_s=_f(26.0), trim_throttle=_f(0.10),
                   pdi_window_min_rad=_f(13.0 * jnp.pi / 180.0), pdi_window_max_rad=_f(20.0 * jnp.pi / 180.0),
                   site_s=_f(site_s), downrange_s=_f(downrange_s), lr_enabled=_f(1.0), program=_f(0.0),
                   guidance_law=_f(df.LAW_SEED), flown=df.apollo11_pad_load(), lpd_click_rad=_f(2.0 * jnp.pi / 180.0),
                   dps_exhaust_velocity_mps=_f(2955.9),
                   rcs_flow_kgps=prop.rcs_thrust_n / prop.rcs_exhaust_velocity_mps,
                   aps_propellant_kg=_f(5_238.0 * LB), rcs_propellant_kg=_f(633.0 * LB), moon=moon, mass=mass,
                   doi=di.DoiParams.default(), ascent=asc_g.AscentParams.default(), nav=NavParams.default(),
                   targets=targets,
                   mixing=_mixing_default(), dap=DapParams.default(), lr=LandingRadarParams.default(),
                   alarms=al.AlarmParams.default())


def _mixing_default():
    """The seed's mixing sequence, except that altitude mixing stops 30 s (not 250 s) before the
    end of the visibility phase: with the Apollo 11 high gate the phase lasts only ≈ 128 s, so the
    seed's 250 s would stop altitude mixing for the whole phase (a chosen value, documented)."""
    from lemsim.lgc.mixing import default_mixing_params
    return replace(default_mixing_params(), altitude_stop_tgo_s=_f(30.0))


@pytree_dataclass
class LgcState:
    """LGC memory: navigation, guidance, mixing, DAP and ROD states, the held commands and the
    LGC's own mass, CG and inertia estimates."""

    nav: NavState
    guidance: dg.GuidanceState
    mixing: MixingState
    dap: DapState
    rod: RodState
    rod_active: Array              # 0/1
    redesignated: Array            # 0/1 (the crew's entry was made)
    pdi_time_s: Array              # time of the guidance initialisation (NaN before)
    cannot_land: Array             # 0/1: PDI not ignited before (f_PF)min (M-PF)
    pdi_central_angle_rad: Array   # f: the LEM's central angle uprange of the platform X axis
    dps_control: Array             # 0/1: the LGC holds the DPS (from ignition on)
    throttle_cmd: Array            # held DPS throttle fraction
    engine_on: Array               # held 0/1
    dps_burned: Array              # 0/1: the DPS commanded on in some frame since the last 2-s cycle
    att_cmd_body_from_m: Array     # (3, 3) held DAP attitude command
    jets_s: Array                  # (16,) this frame's DAP on-time requests
    gimbal_cmd_rad: Array          # (2,) DAP trim command
    mass_kg: Array                 # the LGC's mass estimate (pad load, decremented by its bookkeeping)
    cg_m: Array                    # (3,) its CG estimate (body axes) from that mass
    inertia_kgm2: Array            # (3, 3) its inertia estimate
    altitude_m: Array              # LGC altitude (mixed), display
    altitude_rate_mps: Array
    lpd_angle_rad: Array           # landing-point-designator angle of the site (display, phase 2)
    lpd_azimuth_rad: Array         # the site's angle off the window plane (display)
    tgo_s: Array
    delta_h_m: Array               # LR − IMU altitude of the last cycle (0 without LR data)
    lr_altitude_m: Array
    lr_altitude_good: Array
    lr_velocity_good: Array
    w_h: Array
    w_v: Array
    doi: di.DoiState
    ascent: asc_g.AscentState      # the ascent program (sheet N)
    aps_cmd: Array                 # 0/1: the LGC commands the APS on (ascent program)
    aps_burned: Array              # 0/1: the APS commanded on in some frame since the last 2-s cycle
    aps_level: Array               # the APS thrust fraction the LGC assumes after the last command (DAP-8)
    aps_mean: Array                # ... and its mean over the present frame, for the DAP's feed-forward
    stage_cmd: Array               # 0/1: the LGC has fired the staging (lift-off, ABORT STAGE)
    attitude_hold: Array           # 0/1: the crew's attitude hold was in at the last DAP cycle
    alarms: al.AlarmState          # program alarms and lamps (lgc/alarms.py)
    program: Array                 # the program running (LgcParams.program at the start; lgc/surface.py)
    rendezvous: rdv.RendezvousState | None = None  # program 3 (with LgcParams.rendezvous)


def _mass_estimates(p: LgcParams, mass_kg, staged=0.0):
    """CG and inertia for the DAP from the LGC's mass estimate (its copy of the mass model, the
    DPS load taken as whatever the mass leaves over the dry stages and the pad-loaded APS/RCS;
    once staged, the APS load is what the mass leaves over the ascent stage's dry mass and RCS)."""
    dry = p.mass.descent_dry_kg + p.mass.ascent_dry_kg
    dps = jnp.maximum(mass_kg - dry - p.aps_propellant_kg - p.rcs_propellant_kg, 0.0)
    tab = mass_table(p.mass)
    mp = mass_properties(tab, dps, p.aps_propellant_kg, p.rcs_propellant_kg, 0.0)
    aps = jnp.maximum(mass_kg - p.mass.ascent_dry_kg - p.rcs_propellant_kg, 0.0)
    mp_s = mass_properties(tab, 0.0, aps, p.rcs_propellant_kg, 1.0)
    on = jnp.asarray(staged) > 0.5
    return jnp.where(on, mp_s.cg_m, mp.cg_m), jnp.where(on, mp_s.inertia_kgm2, mp.inertia_kgm2)


def lgc_initial(p: LgcParams, position_m, velocity_mps, body_from_m, pipa_counts, refsmmat, mass_kg,
                cdu_counts=None, time_s=0.0, position_error_m=None, velocity_error_mps=None) -> LgcState:
    """The LGC at the start of a run: the state vector load (the given position and velocity
    plus the given errors, M axes), the pad-loaded mass ``mass_kg``, guidance inactive, the DAP
    holding ``body_from_m``; the displays (altitude, rate) valid from the start."""
    r = _f(position_m) + (0.0 if position_error_m is None else _f(position_error_m))
    v = _f(velocity_mps) + (0.0 if velocity_error_mps is None else _f(velocity_error_mps))
    nav = nav_initial(p.nav, r, v, time_s, pipa_counts)
    z3 = jnp.zeros(3)
    w_m = moon_omega_m(p.moon)
    g_zero = dg.GuidanceState(
        phase=_f(dg.PHASE_INACTIVE), t_s=_f(time_s), t_phase_s=_f(0.0), tgo0_s=_f(0.0),
        coeffs=dg.GuidanceCoefficients(z3, z3), attitude_cmd_rad=z3, at_ftp=_f(1.0),
        site_epoch_g=z3, downrange_epoch_g=z3, omega_moon_g=_f(refsmmat) @ w_m,
        tgo_converged=_f(0.0))
    g_est = _f(body_from_m) if cdu_counts is None else lgc_body_from_m(counts_to_angle(cdu_counts), refsmmat)
    disp = nav_displays(p.nav, nav, refsmmat, g_est, w_m)
    cg, inertia = _mass_estimates(p, _f(mass_kg))
    z = _f(0.0)
    return LgcState(nav=nav, guidance=g_zero, mixing=initial_mixing_state(p.mixing),
                    dap=dap_initial(body_from_m), rod=rod_initial(0.0), rod_active=z, redesignated=z,
                    pdi_time_s=_f(jnp.nan), cannot_land=z, pdi_central_angle_rad=pdi_central_angle(_f(refsmmat) @ r),
                    dps_control=z,
                    throttle_cmd=z, engine_on=z, dps_burned=z, att_cmd_body_from_m=_f(body_from_m),
                    jets_s=jnp.zeros(16), gimbal_cmd_rad=jnp.zeros(2), mass_kg=_f(mass_kg), cg_m=cg,
                    inertia_kgm2=inertia, altitude_m=disp.altitude_m, altitude_rate_mps=disp.altitude_rate_mps,
                    lpd_angle_rad=z, lpd_azimuth_rad=z, tgo_s=z, delta_h_m=z, lr_altitude_m=z, lr_altitude_good=z,
                    lr_velocity_good=z, w_h=z, w_v=z, doi=di.doi_initial(_f(body_from_m)[0]),
                    ascent=asc_g.ascent_initial(_f(body_from_m)[0]), aps_cmd=z, aps_burned=z, aps_level=z, aps_mean=z, stage_cmd=z,
                    attitude_hold=z, alarms=al.AlarmState.initial(), program=_f(p.program))


def pdi_central_angle(position_g):
    """The seed's f (M-PF): the LEM's central angle measured from the platform X axis (the
    landing site at the nominal landing time) in the approach plane, positive uprange:
    f = atan2(−Z, X) with Z downrange."""
    return jnp.arctan2(-position_g[2], position_g[0])


def lr_antenna_command(ls: LgcState):
    """The landing-radar antenna position the LGC commands: 1 (descent) until the visibility
    phase, then 2 (hover)."""
    return jnp.where(ls.guidance.phase >= dg.PHASE_VISIBILITY, 2.0, 1.0)


def lpd_angles(p: LgcParams, gs: dg.GuidanceState, position_g, body_from_g):
    """Landing-point-designator display (M-PD10 inverted), from the LGC's own position and
    attitude: the window angle at which its site appears (elevation below the window reference
    in the body X–Z plane) and the site's angle off that plane (to the right, +Y), so the crew
    can find on the real surface the spot the LGC is flying to."""
    site_now, _ = dg.site_at(gs, gs.t_s)
    l_b = body_from_g @ (site_now - position_g)
    elev = jnp.arctan2(-l_b[0], l_b[2]) + p.targets.window_reference_elevation_rad
    return elev, jnp.arctan2(l_b[1], jnp.hypot(l_b[0], l_b[2]))


def crossing_window_cycles(p: LgcParams, dt_cycle):
    """The cycles over which the FTP switch's derivative takes the demand's slope
    (``ThrottleParams.crossing_window_cycles``; changes no value): the parameter where set (> 0),
    else the period of the radar updates that move the demand in steps — the seed's mixing period
    in LGC cycles (8 s / 2 s = 4), 1 with the flown schedule's updates every cycle."""
    window = p.targets.throttle.crossing_window_cycles
    from_mixing = jnp.where(p.mixing.schedule > 0.5, 1.0, jnp.round(p.mixing.period_s / dt_cycle))
    return jnp.where(window > 0.0, window, from_mixing)


def _lgc_cycle(p: LgcParams, ls: LgcState, inp: LgcInputs, refsmmat, frame, dt_cycle):
    """One 2-s LGC cycle (steps 1–6 of the module docstring). Returns the new LgcState."""
    t = inp.time_s
    s_from_m = s_from_m_at(p.moon, t)
    w_m = moon_omega_m(p.moon)
    # 1. navigation, and the mass bookkeeping on the cycle's sensed ΔV
    # a failed PIPA (B18) gives no ΔV: the LGC coasts on its gravity model (lgc/alarms.py)
    coast = (p.alarms.coast_on_pipa_fail > 0.5) & (inp.discretes.pipa_fail > 0.5)
    nav_new = nav_update(p.nav, ls.nav, jnp.where(coast, ls.nav.pipa_counts, inp.pipa_counts), refsmmat, dt_cycle)
    nav_new = replace(nav_new, pipa_counts=_f(inp.pipa_counts))
    nav = tree_where(frame > 0, nav_new, ls.nav)
    # (SFC-4) on the surface before lift-off (program 2, the ascent not begun) the state vector is
    # the site turning with the Moon, not dead-reckoned: the inertial vertical channel diverges
    # with a time constant √(R/2g) ≈ 730 s (two hours on the pad: −30 km, lgc/surface.py)
    on_surface = (ls.program == sfc.PROGRAM_ASCENT) & (ls.ascent.phase == asc_g.ASC_INACTIVE)
    r_sfc = s_from_m.T @ (s_from_m_at(p.moon, t - dt_cycle) @ ls.nav.position_m)
    held = on_surface & (frame > 0)
    nav = replace(nav, position_m=jnp.where(held, r_sfc, nav.position_m),
                  velocity_mps=jnp.where(held, jnp.cross(w_m, r_sfc), nav.velocity_mps),
                  gravity_mps2=jnp.where(held, lgc_gravity(p.nav, r_sfc), nav.gravity_mps2))
    dv_sensed = jnp.linalg.norm(nav.delta_v_mps) * (frame > 0)
    # the cycle's ΔV is booked to the engine commanded on in some frame of it (a cut-off between
    # cycles leaves the command 0 here, but the burn up to it and the tail-off were in this ΔV)
    mass = jnp.where(ls.dps_burned > 0.5, ls.mass_kg * jnp.exp(-dv_sensed / p.dps_exhaust_velocity_mps),
                     ls.mass_kg)
    mass = jnp.where(ls.aps_burned > 0.5, ls.mass_kg * jnp.exp(-dv_sensed / p.ascent.aps_exhaust_velocity_mps), mass)
    cg, inertia = _mass_estimates(p, mass, ls.stage_cmd)
    g_est = lgc_body_from_m(counts_to_angle(inp.cdu_counts), refsmmat)
    # (SFC-4) and the DAP holds the LEM as it stands: it rests on its gear and turns with the Moon
    # (0.55°/h); an inertial hold fired against the ground until the RCS was empty
    ls = replace(ls, att_cmd_body_from_m=jnp.where(on_surface, g_est, ls.att_cmd_body_from_m))
    gs = ls.guidance
    # 2. landing radar: the reading the hardware delivered, through the LGC's own geometry
    lr = inp.lr
    ba = body_from_antenna(p.lr, lr.antenna_position)
    # 3. mixing
    disp0 = nav_displays(p.nav, nav, refsmmat, g_est, w_m)
    h_imu = disp0.altitude_m
    h_lr = lr_altitude_lgc(lr.slant_range_m, ba @ p.lr.altimeter_beam_antenna, g_est, nav.position_m, p.nav)
    v_lr = lr_velocity_lgc(lr.velocity_antenna_mps, ba, g_est, nav.position_m, w_m)
    lr_on = p.lr_enabled > 0.5
    alt_good = jnp.where(lr_on, lr.altitude_good, 0.0)
    vel_good = jnp.where(lr_on, lr.velocity_good, 0.0)
    lr_axes_m = jnp.swapaxes(g_est, -1, -2) @ ba          # the LR velocity axes in the LGC's axes
    mix, mo = mixing_step(p.mixing, ls.mixing, dt_cycle, h_imu, nav.velocity_mps, h_lr, v_lr,
                          alt_good, vel_good, gs.phase, gs.tgo_s, inp.crew.lr_permit, lr_axes_m)
    nav = apply_lr_corrections(nav, mo.altitude_correction_m, mo.velocity_correction_mps, p.nav)
    disp = nav_displays(p.nav, nav, refsmmat, g_est, w_m)
    nav_in = dg.NavInput(position_m=refsmmat @ nav.position_m, velocity_mps=refsmmat @ nav.velocity_mps,
                         gravity_mps2=refsmmat @ lgc_gravity(p.nav, nav.position_m),
                         altitude_m=disp.altitude_m, altitude_rate_mps=disp.altitude_rate_mps,
                         mass_kg=mass)
    # 4. guidance: PDI initialisation at ignition, then the cycle; the trim throttle for trim_s
    descent_program = (ls.program < 0.5) & (ls.ascent.phase < 0.5)      # off once the ascent/abort starts
    # the PDI window (M-PF): ignite only inside (f_PF)min ≤ f ≤ (f_PF)max; past (f_PF)min the
    # LEM cannot land at the intended site
    f_pf = pdi_central_angle(nav_in.position_m)
    due = descent_program & (gs.phase == dg.PHASE_INACTIVE) & (t >= p.pdi_time_s - 1e-9) & (ls.cannot_land < 0.5)
    start = due & (f_pf <= p.pdi_window_max_rad) & (f_pf >= p.pdi_window_min_rad)
    cannot_land = jnp.maximum(ls.cannot_land, (due & (f_pf < p.pdi_window_min_rad)).astype(jnp.float64))
    ignition_time = jnp.where(start, t, ls.pdi_time_s)
    trimming = t < ignition_time + p.trim_s - 1e-9
    site_epoch_g = refsmmat @ s_from_m.T @ p.site_s        # site now; guidance clock = t
    down_epoch_g = refsmmat @ s_from_m.T @ p.downrange_s
    w_g = refsmmat @ w_m
    back = -w_g * t
    # the law: sheet M (guidance_law 0) or the flown law (1), lgc/descent_flown.py
    # sheet M's powered maneuver begins at throttle-up (the seed's law has no trim period: its
    # regula falsi plans full thrust from t = 0): the first cycle at or after the trim's end
    # re-initialises (T_GO)_0 and the C_i from the state there
    throttle_up = (descent_program & (gs.phase == dg.PHASE_BRAKING) & (p.guidance_law < 0.5)
                   & (p.seed_start_at_throttle_up > 0.5) & (t >= ls.pdi_time_s + p.trim_s - 1e-9)
                   & (t - dt_cycle < ls.pdi_time_s + p.trim_s - 1e-9))
    restart = start | throttle_up

    def _initialize(g):                          # the law's initialisation where a member restarts
        g0 = df.select_initialize(p.guidance_law, p.targets, p.flown, nav_in,
                                  dg.rotate_by_rotation_vector(site_epoch_g, back),
                                  dg.rotate_by_rotation_vector(down_epoch_g, back), w_g, t_s=t)
        return tree_where(restart, g0, g)

    # computed only in the cycles where some member restarts (members.any_member)
    gs_in = jax.lax.cond(any_member(restart), _initialize, lambda g: g, gs)
    targets = replace(p.targets, throttle=replace(p.targets.throttle,
                                                  crossing_window_cycles=crossing_window_cycles(p, dt_cycle)))
    gs_new, out = df.select_cycle(p.guidance_law, targets, p.flown, gs_in, nav_in,
                                  jnp.where(restart, 0.0, dt_cycle))
    # the DOI program keeps the descent guidance as it was (its phase is set by _doi_frame)
    gs_new = tree_where(descent_program, gs_new, gs)
    # 5. crew inputs: ENGINE STOP, LPD entry (once, in phase 2), roll bias, rate of descent
    body_from_g_est = g_est @ refsmmat.T
    crew = inp.crew
    stop = descent_program & (crew.engine_stop > 0.5) & (gs_new.phase > dg.PHASE_INACTIVE)
    gs_new = replace(gs_new, phase=jnp.where(stop, dg.PHASE_TOUCHDOWN, gs_new.phase))
    out = replace(out, engine_off=jnp.where(stop, 1.0, out.engine_off))
    # LPD entry: the scripted crew's reticle reading (once), or attitude-controller clicks, each
    # moving the site one LPD step from the angle displayed (Apollo: 2° per click)
    in_phase2 = gs_new.phase == dg.PHASE_VISIBILITY
    click = in_phase2 & (crew.lpd_clicks != 0.0)
    want = in_phase2 & (((ls.redesignated < 0.5) & (crew.redesignate > 0.5)) | click)
    lpd_now, _ = lpd_angles(p, gs_new, nav_in.position_m, body_from_g_est)
    window = jnp.where(click, lpd_now - crew.lpd_clicks * p.lpd_click_rad, crew.window_angle_rad)
    gs_new, red = dg.redesignate(p.targets, gs_new, nav_in, body_from_g_est, window, want.astype(jnp.float64))
    redesignated = jnp.maximum(ls.redesignated, red.valid)
    lpd, lpd_az = lpd_angles(p, gs_new, nav_in.position_m, body_from_g_est)

    active = descent_program & (gs_new.phase > dg.PHASE_INACTIVE)
    engine = active & (out.engine_off < 0.5)
    rod_now = active & (out.engine_off < 0.5) & (gs_new.phase >= dg.PHASE_HOVER_APPROACH) & (crew.rod_mode > 0.5)
    entering = rod_now & (ls.rod_active < 0.5)
    rod = tree_where(entering, rod_initial(disp.altitude_rate_mps), ls.rod)
    rod = tree_where(rod_now, rod_update(p.dap, rod, crew.rod_clicks), rod)
    up_g = nav_in.position_m / jnp.linalg.norm(nav_in.position_m)
    cos_tilt = jnp.dot(out.body_from_g_cmd[0], up_g)
    thr_rod = rod_throttle(p.dap, rod, disp.altitude_rate_mps, jnp.linalg.norm(nav_in.gravity_mps2),
                           mass, cos_tilt, p.targets.throttle.rated_thrust_n)
    thr_rod = jnp.clip(thr_rod, p.targets.throttle.min_fraction, p.targets.throttle.max_throttleable_fraction)
    throttle = jnp.where(rod_now, thr_rod, jnp.where(trimming, p.trim_throttle, out.throttle))

    att_guid = frames.rot_x(crew.roll_bias_rad) @ out.body_from_g_cmd @ refsmmat
    att_cmd = jnp.where(active & (crew.attitude_hold < 0.5), att_guid, ls.att_cmd_body_from_m)
    new = replace(ls, nav=nav, guidance=gs_new, mixing=mix, rod=rod, rod_active=rod_now.astype(jnp.float64),
                   redesignated=redesignated, pdi_time_s=ignition_time, cannot_land=cannot_land,
                   pdi_central_angle_rad=f_pf,
                   dps_control=jnp.maximum(ls.dps_control, start.astype(jnp.float64)),
                   throttle_cmd=jnp.where(engine, throttle, 0.0), engine_on=engine.astype(jnp.float64),
                   att_cmd_body_from_m=att_cmd, mass_kg=mass, cg_m=cg, inertia_kgm2=inertia,
                   altitude_m=disp.altitude_m, altitude_rate_mps=disp.altitude_rate_mps, lpd_angle_rad=lpd,
                   lpd_azimuth_rad=lpd_az,
                   tgo_s=out.tgo_s, delta_h_m=jnp.where(alt_good > 0.5, mo.delta_h_m, 0.0),
                   lr_altitude_m=jnp.where(alt_good > 0.5, h_lr, 0.0), lr_altitude_good=alt_good,
                   lr_velocity_good=vel_good, w_h=mo.w_h, w_v=mo.w_v)
    new = _ascent_cycle(p, ls, new, inp, dt_cycle, dv_sensed)
    if p.surface is not None:                    # static: the surface sequence loaded (a whole mission)
        new = sfc.surface_cycle(p, new, t, g_est)
    if p.rendezvous is not None:                 # static: program 3 loaded
        new = _rendezvous_cycle(p, new, inp, refsmmat, g_est, dv_sensed)
    return replace(new, dps_burned=_f(0.0), aps_burned=_f(0.0))   # booked: the next cycle's from here


PROGRAM_RENDEZVOUS = 3.0


def _rendezvous_cycle(p: LgcParams, ls: LgcState, inp: LgcInputs, refsmmat, g_est, dv_sensed):
    """Program 3, rendezvous navigation and guidance (``lgc/rendezvous.py``), after the ascent
    cycle: the start (by itself once a mode-(a) ascent has cut off and ``start_delay_s`` has
    passed, or at ``rendezvous.start_time_s``), the 60-s RR observations re-initialising the
    navigation (MC-12), the guidance cycle and the RR designate."""
    pr = p.rendezvous
    rs = ls.rendezvous
    t = inp.time_s
    mu = p.nav.mu_m3ps2
    pa = p.ascent
    gim = counts_to_angle(inp.cdu_counts)
    asc_done = (pa.mode > 0.5) & (ls.ascent.phase >= asc_g.ASC_CUTOFF) & \
        (t >= ls.ascent.cutoff_time_s + pr.start_delay_s - 1e-9)
    begin = (rs.stage == rdv.STAGE_OFF) & (((pr.auto_start > 0.5) & asc_done) | (t >= pr.start_time_s - 1e-9))
    t_i = jnp.where(jnp.isfinite(pr.intercept_time_s), pr.intercept_time_s, asc_g.intercept_time(pa, ls.ascent))
    nav = ls.nav
    rs = tree_where(begin, rdv.start(pr, rs, nav.position_m, nav.velocity_mps, refsmmat, t, t_i, gim), rs)
    active = rs.stage > rdv.STAGE_OFF
    # the burns' sensed ΔV (the cycle's PIPA ΔV while the burn's jets or the APS fired)
    rs = rdv.add_sensed_dv(rs, dv_sensed)
    csm_r, csm_v = rdv.csm_state_lgc(pa.csm_position_m, pa.csm_velocity_mps, pa.csm_epoch_s, t, mu)
    rr = inp.rr if inp.rr is not None else hw.RrLgcReading.none()
    due = active & ~begin & (t >= rs.last_obs_s + pr.est.observation_interval_s - 1e-9)
    platform_from_body = refsmmat @ g_est.T

    def obs(args):
        rs_, r_, v_ = args
        return rdv.observe(pr, rs_, r_, v_, csm_r, csm_v, refsmmat, platform_from_body, rr, t)

    rs, r_new, v_new = jax.lax.cond(due, obs, lambda a: a, (rs, nav.position_m, nav.velocity_mps))
    nav = replace(nav, position_m=r_new, velocity_mps=v_new, gravity_mps2=lgc_gravity(p.nav, r_new))
    rs_g = rdv.guidance_cycle(pr, rs, nav.position_m, nav.velocity_mps, pa.csm_position_m, pa.csm_velocity_mps,
                              pa.csm_epoch_s, pa.plane_normal_m, g_est, refsmmat, gim, t, mu)
    rs = tree_where(active, rs_g, rs)
    att = jnp.where(begin, g_est, ls.att_cmd_body_from_m)
    return replace(ls, rendezvous=rs, nav=nav, att_cmd_body_from_m=att)


def _rendezvous_dap(p: LgcParams, ls: LgcState, inp: LgcInputs, refsmmat, g_est):
    """Program 3 at a DAP cycle: the box-52 rate command integrated into the attitude command
    while steering, and the jets of the burn or translation. Returns (ls, attitude command,
    jets)."""
    pr = p.rendezvous
    rs = ls.rendezvous
    dv = pipa_delta_v_m(p.nav, ls.nav, inp.pipa_counts, refsmmat)
    tail = p.ascent.aps_tail_off_impulse_ns / ls.mass_kg
    rs_new, att, jets = rdv.dap_cycle(pr, rs, dv, g_est, refsmmat, ls.mass_kg, p.dap.translation_select,
                                      p.dap.jet_failed, tail, p.dap.cycle_s)
    active = rs.stage > rdv.STAGE_OFF
    rs_new = tree_where(active, rs_new, rs)
    steer = active & ((rs.burn == rdv.BURN_ORIENT) | (rs.burn == rdv.BURN_THRUST))
    att_cmd = jnp.where(steer, att, ls.att_cmd_body_from_m)
    jets = jnp.where(active, jets, 0.0)
    return replace(ls, rendezvous=rs_new), att_cmd, jets


def _ascent_cycle(p: LgcParams, ls_old: LgcState, ls: LgcState, inp: LgcInputs, dt_cycle, dv_sensed):
    """The ascent program's 2-s cycle (sheet N, ``lgc/ascent.py``) after navigation: the start
    (program 2 at ``ascent.ignition_time_s``: stage and APS on, vertical rise; ABORT during a
    powered descent: DPS at the FTP, steering at once; ABORT STAGE: stage and APS, also after an
    ABORT), the N-43 sample of the cycle's sensed ΔV, the guidance cycle and the held commands
    (thrust attitude, APS / DPS on, staging). The descent guidance stops once the ascent starts."""
    t = inp.time_s
    pa = p.ascent
    asc = ls.ascent
    crew = inp.crew
    mu = p.nav.mu_m3ps2
    idle = asc.phase < 0.5
    surface = (ls.program > 1.5) & idle & (t >= asc_g.liftoff_time(pa, asc) - 1e-9)   # pre-launch or pad load
    gph = ls_old.guidance.phase
    in_descent = (ls.program < 0.5) & idle & (gph > dg.PHASE_INACTIVE) & (gph < dg.PHASE_TOUCHDOWN)
    abort_stage = in_descent & (crew.abort_stage > 0.5)
    abort_dps = in_descent & (crew.abort > 0.5) & ~abort_stage
    restage = (asc.engine == asc_g.ENGINE_DPS) & (asc.phase < asc_g.ASC_CUTOFF) & (crew.abort_stage > 0.5)
    aps_start = surface | abort_stage | restage
    start = aps_start | abort_dps
    engine = jnp.where(aps_start, asc_g.ENGINE_APS, asc_g.ENGINE_DPS)
    # staging: the LGC's mass becomes the ascent stage's pad load
    staging = aps_start & (ls.stage_cmd < 0.5)
    mass = jnp.where(staging, p.mass.ascent_dry_kg + p.aps_propellant_kg + p.rcs_propellant_kg, ls.mass_kg)
    stage_cmd = jnp.maximum(ls.stage_cmd, aps_start.astype(jnp.float64))
    burning = (ls_old.aps_cmd > 0.5) | ((ls_old.engine_on > 0.5) & (ls_old.ascent.phase > 0.5))
    nav = ls.nav

    def _program(a):                             # the start, the N-43 sample and the guidance cycle
        a = tree_where(start, asc_g.ascent_start(pa, a, t, engine, surface, mu), a)
        a = asc_g.ascent_fit_sample(a, t, dv_sensed, dt_cycle, burning & ~start)
        return asc_g.ascent_guidance(pa, a, nav.position_m, nav.velocity_mps, lambda x: lgc_gravity(p.nav, x), mu,
                                     p.nav.site_radius_m, t, mass, dt_cycle)

    # idle and not starting, the three leave the program's state as it is (the sample takes none,
    # the guidance keeps an inactive state): run them only in the cycles where some member starts
    # or flies the program (members.any_member; the Kepler and Lambert iterations are a twentieth
    # of a descent batch's frame time)
    asc = jax.lax.cond(any_member(start | ~idle), _program, lambda a: a, asc)
    on = asc.phase > 0.5
    powered = on & (asc.phase < asc_g.ASC_CUTOFF)
    aps = powered & (asc.engine == asc_g.ENGINE_APS)
    dps = powered & (asc.engine == asc_g.ENGINE_DPS)
    att = jnp.where(powered, asc_g.thrust_attitude(asc.u_cmd, asc_g.steering_plane_normal(pa, asc)),
                    ls.att_cmd_body_from_m)
    cg, inertia = _mass_estimates(p, mass, stage_cmd)
    return replace(ls, ascent=asc, aps_cmd=aps.astype(jnp.float64), stage_cmd=stage_cmd,
                   engine_on=jnp.where(on, dps.astype(jnp.float64), ls.engine_on),
                   throttle_cmd=jnp.where(on, jnp.where(dps, p.targets.throttle.ftp_fraction, 0.0), ls.throttle_cmd),
                   dps_control=jnp.maximum(ls.dps_control, dps.astype(jnp.float64)),
                   att_cmd_body_from_m=att, mass_kg=mass, cg_m=cg, inertia_kgm2=inertia,
                   tgo_s=jnp.where(on, asc.tgo_s, ls.tgo_s))


def _ascent_frame(p: LgcParams, ls: LgcState, inp: LgcInputs, dt) -> LgcState:
    """Per base frame while the ascent program runs: the engine-off signal at the scheduled
    cut-off time (N-47, N-51); the APS command of the cut-off frame is the fraction of the frame
    before it (the DPS's is rounded to the nearest frame)."""
    asc, on = asc_g.ascent_cutoff(ls.ascent, inp.time_s, dt)
    aps = on * (asc.engine == asc_g.ENGINE_APS)
    dps = (on > 0.5).astype(jnp.float64) * (asc.engine == asc_g.ENGINE_DPS)
    # DAP-8's assumed thrust after this frame's command (with program 3 loaded, after its own:
    # lgc_after_cycle). Only here, in the ascent's branch: a descent that never starts the APS
    # pays nothing per frame
    level, mean = (ls.aps_level, ls.aps_mean) if p.rendezvous is not None else aps_thrust_model(p, ls.aps_level,
                                                                                                 aps, dt)
    return replace(ls, ascent=asc, aps_cmd=aps, aps_level=level, aps_mean=mean, engine_on=dps,
                   throttle_cmd=jnp.where(dps > 0.5, ls.throttle_cmd, 0.0))


def _doi_frame(p: LgcParams, ls: LgcState, inp: LgcInputs, refsmmat, do_lgc, dt):
    """The DOI program's work in a frame: the 2-s V̄_G cycle after navigation (``do_lgc``), then the
    per-frame ignition / throttle / cut-off logic (DOI-1…5); the held commands it sets."""
    t = inp.time_s
    nav = ls.nav
    ds = ls.doi
    ds_cyc = di.doi_cycle(p.doi, ds, nav.position_m, nav.velocity_mps, lgc_gravity(p.nav, nav.position_m),
                          p.nav.mu_m3ps2, t)
    ds = tree_where(do_lgc, ds_cyc, ds)
    dv = pipa_delta_v_m(p.nav, nav, inp.pipa_counts, refsmmat)
    ds, engine, throttle = di.doi_frame(p.doi, ds, t, dt, dv, ls.mass_kg, p.targets.throttle.rated_thrust_n,
                                        ls.throttle_cmd, p.targets.throttle.min_fraction)
    att = di.thrust_attitude(ds.u_cmd, ls.att_cmd_body_from_m)
    hold = (ds.cut > 0.5) | (inp.crew.attitude_hold > 0.5)
    att = jnp.where(hold, ls.att_cmd_body_from_m, att)
    gs = replace(ls.guidance, phase=jnp.where(engine > 0.5, di.PHASE_DOI_BURN, dg.PHASE_INACTIVE))
    return replace(ls, doi=ds, guidance=gs, engine_on=engine, throttle_cmd=throttle, att_cmd_body_from_m=att,
                   dps_control=jnp.maximum(ls.dps_control, engine))


def _dap_cycle(p: LgcParams, ls: LgcState, inp: LgcInputs, refsmmat, tables):
    g_est = lgc_body_from_m(counts_to_angle(inp.cdu_counts), refsmmat)
    rdv_jets = jnp.zeros(16)
    if p.rendezvous is not None:                 # static: program 3's steering and jets
        ls, att_rdv, rdv_jets = _rendezvous_dap(p, ls, inp, refsmmat, g_est)
        ls = replace(ls, att_cmd_body_from_m=att_rdv)
    ds, w = dap_rate_estimate(p.dap, ls.dap, g_est, ls.inertia_kgm2)
    # attitude hold: the attitude of the moment it is selected, turned at the controller's rate
    # (body axes: C ← exp(−[ω Δt ×]) C)
    hold = inp.crew.attitude_hold > 0.5
    base = jnp.where(ls.attitude_hold > 0.5, ls.att_cmd_body_from_m, g_est)
    att_cmd = jnp.where(hold, frame_rotation(inp.crew.aca_rate_radps * p.dap.cycle_s) @ base,
                        ls.att_cmd_body_from_m)
    ds, jets, gim = dap_update(p.dap, ds, att_cmd, g_est, w, ls.inertia_kgm2, ls.cg_m,
                               aps_thrust_n=ls.aps_mean * p.ascent.aps_thrust_n, tables=tables)  # DAP-8
    jets = jets * (1.0 - p.alarms.dap_off_without_attitude * ls.alarms.no_att)   # NO ATT: no attitude jets
    # translation: the jets that push along the controller's axes, on for the whole cycle
    # (the larger on-time; at a tie — both 0 — the attitude's, whose derivative passes zero on-times:
    # DAP-9. jnp.maximum would halve it there.)
    tr = translation_jets(p.dap, inp.crew.ttca) * p.dap.cycle_s
    jets = jnp.where(tr > jets, tr, jets)            # (a NaN on-time stays)
    if p.rendezvous is not None:
        # program 3's burn / translation jets, the same max; in derivative the burn's where it fires
        # (TG-4d): its loop on V̄_G delivers what it commands, and an attitude pulse that outlasts a
        # burn's pulse on a jet (its last, short ones) must not drop what that pulse carries
        merged = jnp.where(rdv_jets > jets, rdv_jets, jets)
        jets = value_with_derivative(merged, jnp.where(rdv_jets > 0.0, rdv_jets, jets))
    # RCS bookkeeping: the jet on-times the DAP itself commands, at the pad-loaded jet flow
    mass = ls.mass_kg - jnp.sum(jets) * p.rcs_flow_kgps
    return replace(ls, dap=ds, jets_s=jets, gimbal_cmd_rad=gim, mass_kg=mass, att_cmd_body_from_m=att_cmd,
                   attitude_hold=hold.astype(jnp.float64))


def lgc_period_frames(dt, frame_dtype=jnp.int64):
    """Base frames per 2-s LGC cycle (the LGC samples its radar and crew inputs on these)."""
    return jnp.maximum(jnp.round(LGC_CYCLE_S / dt), 1.0).astype(frame_dtype)


def lgc_frame(p: LgcParams, ls: LgcState, inp: LgcInputs, frame, dt, refsmmat) -> LgcState:
    """The LGC's work in base frame ``frame`` (integer counter): the 2-s cycle when
    ``frame % round(2 s/dt) == 0``, the DAP when ``frame % round(0.1 s/dt) == 0``; otherwise the
    held commands and no new jet requests. It reads only ``inp`` (its hardware), its memory
    ``ls``, its pad loads ``p`` and its REFSMMAT. ``lax.cond`` keeps the idle frames cheap under
    jit; under vmap it becomes a select and stays correct. :func:`lgc_cycle_stage`, then
    :func:`lgc_after_cycle` (``sim.step`` runs the two apart: the first in the sampling frames only)."""
    do_lgc = (p.enabled > 0.5) & (frame % lgc_period_frames(dt, frame.dtype) == 0)
    antenna_cmd = lr_antenna_command(ls)          # where the radar was told to be for this reading
    ls = lgc_cycle_stage(p, ls, inp, frame, dt, refsmmat, do_lgc)
    return lgc_after_cycle(p, ls, inp, frame, dt, refsmmat, do_lgc, antenna_cmd)


def lgc_cycle_stage(p: LgcParams, ls: LgcState, inp: LgcInputs, frame, dt, refsmmat, do_lgc) -> LgcState:
    """The 2-s cycle (navigation, radar and mixing, guidance, displays) where ``do_lgc``."""
    dt_cycle = lgc_period_frames(dt, frame.dtype).astype(jnp.float64) * dt
    return jax.lax.cond(do_lgc, lambda x: _lgc_cycle(p, x, inp, refsmmat, frame, dt_cycle), lambda x: x, ls)


def lgc_after_cycle(p: LgcParams, ls: LgcState, inp: LgcInputs, frame, dt, refsmmat, did_cycle,
                    antenna_cmd) -> LgcState:
    """The rest of the LGC's frame after its cycle stage: the DOI and ascent programs' per-frame
    work, the alarms, the DAP when ``frame % round(0.1 s/dt) == 0``. ``did_cycle``: the 2-s cycle
    ran in this frame; ``antenna_cmd``: the landing-radar antenna position commanded before it."""
    dap_period = jnp.maximum(jnp.round(p.dap.cycle_s / dt), 1.0).astype(frame.dtype)
    dt_cycle = lgc_period_frames(dt, frame.dtype).astype(jnp.float64) * dt
    on = p.enabled > 0.5
    do_dap = on & (frame % dap_period == 0)
    do_doi = on & (p.program > 0.5) & (p.program < 1.5)
    ls = jax.lax.cond(do_doi, lambda x: _doi_frame(p, x, inp, refsmmat, did_cycle, dt), lambda x: x, ls)
    do_asc = on & (ls.ascent.phase > 0.5)
    # a real branch in a batch too (members.any_member): each member keeps its own by the where
    ls = jax.lax.cond(any_member(do_asc), lambda x: tree_where(do_asc, _ascent_frame(p, x, inp, dt), x),
                      lambda x: x, ls)
    phase = ls.guidance.phase
    flying = (phase > dg.PHASE_INACTIVE) & (phase < dg.PHASE_TOUCHDOWN)
    descent = flying & (ls.program < 0.5)
    alarms = al.alarm_frame(p.alarms, ls.alarms, inp, did_cycle, flying & on, descent & on, p.lr_enabled > 0.5,
                            ls.lr_altitude_good, ls.lr_velocity_good, antenna_cmd, dt_cycle)
    ls = replace(ls, alarms=alarms)
    ls = replace(ls, jets_s=jnp.zeros(16))
    tables = jet_tables(p.dap)       # parameters only: outside the conditional, out of the loop
    if p.rendezvous is not None:                 # the feed-forward's thrust of this frame (below)
        ls = replace(ls, aps_mean=aps_thrust_model(p, ls.aps_level, ls.aps_cmd, dt)[1])
    ls = jax.lax.cond(do_dap, lambda x: _dap_cycle(p, x, inp, refsmmat, tables), lambda x: x, ls)
    if p.rendezvous is not None:                 # program 3 holds the APS once it runs
        rs = ls.rendezvous
        ls = replace(ls, aps_cmd=jnp.where(on & (rs.stage > rdv.STAGE_OFF), rs.aps_on, ls.aps_cmd))
        # DAP-8's assumed thrust after the frame's final command (the ascent program's too: with
        # program 3 loaded the ascent branch leaves it to here)
        ls = replace(ls, aps_level=aps_thrust_model(p, ls.aps_level, ls.aps_cmd, dt)[0])
    # the engines commanded in this frame, for the next cycle's mass bookkeeping
    return replace(ls, dps_burned=jnp.maximum(ls.dps_burned, ls.engine_on),
                   aps_burned=jnp.maximum(ls.aps_burned, ls.aps_cmd))


def aps_thrust_model(p: LgcParams, level, command, dt):
    """DAP-8's APS thrust as the LGC assumes it: its own command through a first-order response
    whose time constant is the pad's tail-off impulse over the rated thrust (the F·τ tail-off the
    cut-off compensation, N-47/N-51, assumes). Returns (the fraction at the frame's end, its mean over
    the frame) for ``level`` at the frame's start and the frame's ``command``."""
    return first_order_response(level, command, dt, p.ascent.aps_tail_off_impulse_ns / p.ascent.aps_thrust_n)


def lgc_channels(ls: LgcState) -> dict:
    """Telemetry of the LGC (``lgc.*``, ``lr.*``, ``dap.*``)."""
    out = {
        "lgc.phase": ls.guidance.phase,
        "lgc.program": ls.program,
        "lgc.altitude_m": ls.altitude_m,
        "lgc.altitude_rate_mps": ls.altitude_rate_mps,
        "lgc.tgo_s": ls.tgo_s,
        "lgc.throttle_command": ls.throttle_cmd,
        "lgc.engine_on": ls.engine_on,
        "lgc.rod_active": ls.rod_active,
        "lgc.redesignated": ls.redesignated,
        "lgc.doi_v_go_mps": ls.doi.v_go_mps,
        "lr.delta_h_m": ls.delta_h_m,
        "lr.lgc_altitude_m": ls.lr_altitude_m,
        "lr.altitude_good": ls.lr_altitude_good,
        "lr.velocity_good": ls.lr_velocity_good,
        "lr.w_h": ls.w_h,
        "lr.w_v": ls.w_v,
        "lgc.mass_kg": ls.mass_kg,
        "lgc.cannot_land": ls.cannot_land,
        "lgc.pdi_central_angle_deg": ls.pdi_central_angle_rad * (180.0 / jnp.pi),
        "lgc.lpd_angle_deg": ls.lpd_angle_rad * (180.0 / jnp.pi),
        **ascent_channels(ls.ascent, ls),
    }
    for i, a in enumerate("xyz"):
        out[f"lgc.position_{a}_m"] = ls.nav.position_m[i]
        out[f"lgc.velocity_{a}_mps"] = ls.nav.velocity_mps[i]
    out.update(dap_channels(ls.dap))
    out.update(al.alarm_channels(ls.alarms))
    if ls.rendezvous is not None:
        out.update(rdv.rendezvous_channels(ls.rendezvous))
    return out


def ascent_channels(a: asc_g.AscentState, ls: LgcState) -> dict:
    """Telemetry of the ascent program (``lgc.ascent_*``); ASCENT_CHANNELS lists them."""
    return {
        "lgc.ascent_phase": a.phase,
        "lgc.ascent_engine": a.engine,
        "lgc.ascent_v_g_mps": jnp.linalg.norm(a.vg_mps),
        "lgc.ascent_ve_mps": a.ve_mps,
        "lgc.ascent_tau_s": a.tau_s,
        "lgc.ascent_fit_ok": a.fit_ok,
        "lgc.ascent_tail_off_s": a.tail_off_s,
        "lgc.ascent_lambert_valid": a.lambert_valid,
        "lgc.aps_command": ls.aps_cmd,
        "lgc.aps_thrust_model": ls.aps_level,
        "lgc.stage_command": ls.stage_cmd,
    }


#: (name, unit, frame, description) of :func:`ascent_channels`
ASCENT_CHANNELS: list[tuple[str, str, str, str]] = [
    ("lgc.ascent_phase", "1", "-", "Ascent program phase: 0 inactive, 1 vertical rise, 2 steering (N-50), "
                                   "3 (T_GO)min attitude hold, 4 cut-off signal sent."),
    ("lgc.ascent_engine", "1", "-", "Engine the ascent program burns: 0 none, 1 APS, 2 DPS (ABORT)."),
    ("lgc.ascent_v_g_mps", "m/s", "M", "|V̄_G|: velocity to be gained of the last cycle (N-PA2)."),
    ("lgc.ascent_ve_mps", "m/s", "-", "Exhaust velocity V_e the ascent guidance used (N-43 fit or pre-loaded)."),
    ("lgc.ascent_tau_s", "s", "-", "τ = m/ṁ referred to the last cycle, as the ascent guidance used it (N-43)."),
    ("lgc.ascent_fit_ok", "1", "-", "1 while V_e and τ come from the N-43 least-squares fit of PIPA data."),
    ("lgc.ascent_tail_off_s", "s", "-", "Tail-off compensation time T_E = ΔV_tail/A_T (N-47, N-51)."),
    ("lgc.ascent_lambert_valid", "1", "-", "Mode (a): 1 when the last cycle's Lambert to the CSM at T_I was valid."),
    ("lgc.aps_command", "1", "-", "1 while the LGC commands the ascent engine on."),
    ("lgc.aps_thrust_model", "1", "-", "APS thrust (fraction of the pad's rating) the DAP's offset-torque feed-forward "
                                       "assumes (DAP-8): the LGC's command through its first-order response, τ = the "
                                       "pad's tail-off impulse over the thrust."),
    ("lgc.stage_command", "1", "-", "1 once the LGC has fired the staging (lift-off or ABORT STAGE)."),
]


#: (name, unit, frame, description) of :func:`lgc_channels`, gathered by ``sim.telemetry``.
LGC_CHANNELS: list[tuple[str, str, str, str]] = [
    ("lgc.phase", "1", "-", "Descent guidance phase: 0 inactive, 0.5 DOI burn, 1 braking (flown law: P63), "
                            "2 visibility (flown law: P64 approach), 3 hover approach, 4 vertical descent, "
                            "5 touchdown (engine off)."),
    ("lgc.program", "1", "-", "The program running: 0 powered descent, 1 DOI, 2 ascent (with its pre-launch), "
                              "3 rendezvous from the start; a whole mission switches 0 → 2 at touchdown "
                              "(lgc/surface.py; program 3 runs beside 2 after the cut-off, rdv.stage)."),
    ("lgc.altitude_m", "m", "S", "LGC altitude h = |r| − R*_M after landing-radar mixing (last 2-s cycle)."),
    ("lgc.altitude_rate_mps", "m/s", "S", "LGC altitude rate ḣ = v · r̂ (last cycle)."),
    ("lgc.tgo_s", "s", "-", "Guidance time to go T_GO of the present phase (0 outside phases 1, 2)."),
    ("lgc.throttle_command", "1", "-", "LGC DPS throttle command (held between 2-s cycles)."),
    ("lgc.engine_on", "1", "-", "1 while the LGC commands the DPS on."),
    ("lgc.rod_active", "1", "-", "1 while the manual rate-of-descent mode flies the throttle."),
    ("lgc.redesignated", "1", "-", "1 once the crew's landing-site redesignation was accepted."),
    ("lgc.cannot_land", "1", "-", "1 once PDI was due past the window's (f_PF)min: the LEM cannot land at the site (M-PF)."),
    ("lgc.pdi_central_angle_deg", "deg", "G", "The seed's f: LGC central angle uprange of the platform X axis (last cycle)."),
    ("lgc.mass_kg", "kg", "-", "LGC mass estimate: pad load decremented by the rocket equation on the sensed ΔV."),
    ("lgc.lpd_angle_deg", "deg", "B", "Landing-point-designator angle of the LGC's site on the window line (phase 2)."),
    ("lgc.doi_v_go_mps", "m/s", "-", "DOI program: velocity still to be gained along the thrust axis, "
                                     "V̄_G · û (0 in the descent program)."),
    ("lgc.site_latitude_deg", "deg", "S", "Latitude of the LGC's target landing site (after any redesignation)."),
    ("lgc.site_longitude_deg", "deg", "S", "East longitude of the LGC's target landing site."),
    ("lr.delta_h_m", "m", "S", "Measured-minus-computed altitude ΔH = h_LR − h_IMU (0: no good LR data)."),
    ("lr.lgc_altitude_m", "m", "S", "LR altitude as the LGC forms it (slant range along its local vertical)."),
    ("lr.altitude_good", "1", "-", "LR altitude data good and used (last cycle)."),
    ("lr.velocity_good", "1", "-", "LR velocity data good and used (last cycle)."),
    ("lr.w_h", "1", "-", "Altitude mixing weight W_h at the LGC altitude."),
    ("lr.w_v", "1", "-", "Velocity mixing weight W_v at the LGC altitude."),
    ("lr.slant_range_m", "m", "-", "LR altimeter-beam slant range, measured and quantised (0: not good)."),
    ("lr.altitude_m", "m", "S", "LR altitude: slant range × cos of the beam's angle from the true vertical."),
    *[(f"lr.velocity_{a}_mps", "m/s", "LR antenna", f"LR velocity relative to the surface, antenna {a.upper()}")
      for a in "xyz"],
    *[(f"lgc.position_{a}_m", "m", "M", f"LGC navigated position, {a.upper()} component") for a in "xyz"],
    *[(f"lgc.velocity_{a}_mps", "m/s", "M", f"LGC navigated inertial velocity, {a.upper()} component")
      for a in "xyz"],
    *ASCENT_CHANNELS,
    ("dap.jets_commanded", "1", "-", "Number of jets the DAP commanded in its last cycle."),
    *[(f"dap.error_{a}_deg", "deg", "B", f"DAP attitude error, {a.upper()} component") for a in "xyz"],
    *[(f"dap.rate_error_{a}_degps", "deg/s", "B", f"DAP rate error, {a.upper()} component") for a in "xyz"],
    *al.ALARM_CHANNELS,
]
