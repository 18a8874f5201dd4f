"""Scenarios: TOML files validated by pydantic, turned into ``SimParams``/``SimState``.

Every field carries its unit in its name (``periapsis_altitude_nmi``, ``latitude_deg``).
Unknown keys and out-of-range values are rejected before anything runs, with the dotted
field name and the allowed range (``ScenarioError``). Types are strict (``true`` is not a
number, ``"1e3"`` is not a float), every float must be finite, and anything that fails while
a scenario is built is reported as a ``ScenarioError`` naming the section. Built-in scenarios
ship inside the package (``lemsim/scenarios/*.toml``); ``lemsim scenarios`` lists them, and a
name is looked up only among them.
"""

from __future__ import annotations

import dataclasses
import datetime
import difflib
import functools
import json
import math
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import jax
import jax.numpy as jnp
import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from lemsim import frames, jitcache
from lemsim.displays.visual import VisualParams
from lemsim.lgc.computer import LgcParams, lgc_initial
from lemsim.lgc.ascent_prelaunch import ascent_refsmmat, lgc_prelaunch, program2_prelaunch, site_position_m
from lemsim.sensors.landing_radar import LandingRadarParams
from lemsim.sim.crew import CrewParams, crew_initial
from lemsim.sim.sensors import sensor_initial
from lemsim.lgc.conics import state_from_apsides
from lemsim.pgns.imu import ImuCommands, ImuDrive, ImuParams, euler_dcm, imu_initial_state, imu_update
from lemsim.pytree import NotAValue, leaf_paths, replace, replace_path, strong_types
from lemsim.sim import sequencer as seq
from lemsim.sim.dispersions import DispersionsSection, check as check_dispersions
from lemsim.sim.run import RunConfig
from lemsim.sim.scenario_alignment import AlignmentSection
from lemsim.sim.scenario_events import CrewSection, EventSpec, build_table
from lemsim.sim.step import lvlh_from_m, moon_omega_m
from lemsim.sim.state import SimParams, SimState, Touchdown, new_touchdown, prng_key
from lemsim.time import Epoch
from lemsim.units import ARCSEC, DEG, FT, NMI
from lemsim.vehicle.dynamics import RigidState
from lemsim.vehicle.mass import MassParams, mass_properties
from lemsim.vehicle.propulsion import PropulsionParams, dps_trim_command
from lemsim.vehicle.csm import csm_from_state
from lemsim.world import moon, terrain
from lemsim.world.gravity import GravityParams, gravity_m_at, low_degree_gravity, spherical_gravity
from lemsim.world.ephemeris import ephemeris_table


class ScenarioError(ValueError):
    """A scenario that cannot run; the message names each bad field and its allowed range."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


#: the largest seed: the PRNG keys are made from seed and seed + 1 as 64-bit integers
MAX_SEED = 2**63 - 2


def _is_number(x) -> bool:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return False
    try:
        return math.isfinite(float(x))
    except OverflowError:
        return False


def _param_value(v):
    """A parameter value: a finite number, a list of them, or a list of such lists."""
    if _is_number(v):
        return float(v)
    if isinstance(v, (list, tuple)) and v and all(_is_number(x) for x in v):
        return [float(x) for x in v]
    if isinstance(v, (list, tuple)) and v and all(
            isinstance(r, (list, tuple)) and r and all(_is_number(x) for x in r) for r in v):
        return [[float(x) for x in r] for r in v]
    raise ValueError("must be a finite number, a list of finite numbers or a list of such lists "
                     "(true/false and strings are not numbers)")


ParamValue = Annotated[Any, AfterValidator(_param_value)]


class RunSection(_Model):
    duration_s: float = Field(3600.0, gt=0.0, le=30 * 86400.0, description="Simulated time to run.")
    base_rate_hz: float = Field(20.0, ge=1.0, le=1000.0, description="Base frame rate (RK4 step).")
    record_rate_hz: float = Field(1.0, ge=1e-4, le=1000.0,
                                  description="Telemetry records per second; must divide base_rate_hz.")
    chunk_records: int = Field(50, ge=1, le=100_000, description="Records per device chunk. The chunk compiles once per value and structure (not per record rate); the built-ins and the tests use 50, so they share compiled code.")
    seed: int = Field(0, ge=0, le=MAX_SEED, description="Master PRNG seed.")
    stop_on_touchdown: bool = Field(True, description="End the run at touchdown.")
    stop_on_propellant_out: bool = Field(True, description="End the run when the DPS runs dry while commanded on.")

    @model_validator(mode="after")
    def _rates(self):
        ratio = self.base_rate_hz / self.record_rate_hz
        if not math.isfinite(ratio) or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"record_rate_hz ({self.record_rate_hz}) must divide base_rate_hz "
                             f"({self.base_rate_hz}) into a whole number of frames")
        n = self.duration_s * self.record_rate_hz
        if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
            record_s, k = 1.0 / self.record_rate_hz, max(math.floor(n), 1)
            raise ValueError(f"duration_s ({self.duration_s:g}) must be a whole number (≥ 1) of record intervals "
                             f"(1/record_rate_hz = {record_s:g} s): e.g. {k * record_s:g} or {(k + 1) * record_s:g}")
        return self


class VehicleSection(_Model):
    dps_propellant_kg: float = Field(18_184.2 * 0.45359237, ge=0.0, le=9_000.0,
                                     description="DPS propellant loaded (default 18,184.2 lb [FP]).")
    aps_propellant_kg: float = Field(5_238.0 * 0.45359237, ge=0.0, le=2_500.0,
                                     description="APS propellant loaded.")
    rcs_propellant_kg: float = Field(633.0 * 0.45359237, ge=0.0, le=400.0,
                                     description="RCS propellant, systems A and B together.")
    descent_dry_kg: float | None = Field(None, gt=0.0, le=5_000.0,
                                         description="Override of the descent-stage dry mass (vehicle/mass.py).")
    ascent_dry_kg: float | None = Field(None, gt=0.0, le=5_000.0,
                                        description="Override of the ascent-stage dry mass with crew.")
    staged: bool = Field(False, description="Start with the descent stage already left behind.")
    stage_at_s: float | None = Field(None, ge=0.0, description="Scheduled staging time (s from the epoch).")
    dps_trim: bool = Field(True, description="Gimbal drive trims the DPS thrust through the CG.")


class Attitude(_Model):
    """Body attitude relative to LVLH (X up, Z along the horizontal velocity), FDAI order."""

    pitch_deg: float = Field(0.0, ge=-180.0, le=180.0, description="About LVLH Y, first.")
    yaw_deg: float = Field(0.0, ge=-90.0, le=90.0, description="About the new Z, second.")
    roll_deg: float = Field(0.0, ge=-180.0, le=180.0, description="About the new X (body X), third.")
    rates_degps: tuple[float, float, float] = Field((0.0, 0.0, 0.0),
                                                    description="Body rates p, q, r (each within ±360 deg/s).")

    @field_validator("rates_degps")
    @classmethod
    def _rates(cls, v):
        if any(abs(x) > 360.0 for x in v):
            raise ValueError("each rate must be within ±360 deg/s")
        return v


class OrbitInitial(_Model):
    """Conic elements in the selenographic frame at the epoch (equator of the Moon)."""

    periapsis_altitude_nmi: float = Field(ge=-50.0, le=20_000.0, description="Above R_M = 1,738.09 km.")
    apoapsis_altitude_nmi: float = Field(ge=-50.0, le=200_000.0, description="Above R_M.")
    inclination_deg: float = Field(0.0, ge=0.0, le=180.0, description="To the lunar equator; > 90: retrograde.")
    raan_deg: float = Field(0.0, ge=-360.0, le=360.0, description="Ascending node from the S-frame X axis.")
    arg_periapsis_deg: float = Field(0.0, ge=-360.0, le=360.0, description="From the node (circular: 0).")
    true_anomaly_deg: float = Field(0.0, ge=-360.0, le=360.0,
                                    description="From periapsis (circular: argument of latitude).")

    @model_validator(mode="after")
    def _apsides(self):
        if self.apoapsis_altitude_nmi < self.periapsis_altitude_nmi:
            raise ValueError("apoapsis_altitude_nmi must be ≥ periapsis_altitude_nmi")
        return self


class StateInitial(_Model):
    position_m: tuple[float, float, float] = Field(description="CG position, M-frame.")
    velocity_mps: tuple[float, float, float] = Field(description="CG inertial velocity, M-frame.")

    @model_validator(mode="after")
    def _above_centre(self):
        floor = moon.RADIUS_M - 10_000.0              # below the lowest terrain (≈ −9 km)
        if math.dist(self.position_m, (0, 0, 0)) < floor:
            raise ValueError(f"position_m must be outside the Moon (|r| ≥ {floor / 1000:,.1f} km: the radius "
                             f"{moon.RADIUS_M / 1000:,.1f} km less 10 km)")
        return self


class LandedInitial(_Model):
    latitude_deg: float = Field(ge=-90.0, le=90.0, description="Selenographic latitude of the site.")
    longitude_deg: float = Field(ge=-180.0, le=360.0, description="Selenographic east longitude.")
    heading_deg: float = Field(0.0, ge=-360.0, le=360.0, description="Azimuth of body +Z from north.")


class DescentOrbitInitial(_Model):
    """The LEM at perilune of a descent orbit aimed at a landing site (powered-descent start).

    The orbit plane holds the site as it will be at ``landing_time_s`` (the Moon turns under
    the orbit meanwhile) and crosses it heading ``approach_azimuth_deg``; the LEM starts
    ``pdi_range_deg`` of central angle uprange of the site, at the perilune.
    """

    site_latitude_deg: float = Field(ge=-90.0, le=90.0, description="Targeted landing site latitude.")
    site_longitude_deg: float = Field(ge=-180.0, le=360.0, description="Targeted site east longitude.")
    landing_time_s: float = Field(gt=0.0, le=3600.0, description="Nominal time from the epoch to landing.")
    pdi_range_deg: float = Field(gt=0.0, le=60.0, description="Central angle from the start to the site.")
    approach_azimuth_deg: float = Field(-90.0, ge=-360.0, le=360.0,
                                        description="Inertial heading over the site (from north; -90: west).")
    perilune_altitude_ft: float = Field(50_000.0, gt=0.0, le=200_000.0, description="Altitude at the start.")
    apolune_altitude_nmi: float = Field(60.0, gt=0.0, le=500.0, description="Apolune of the descent orbit.")
    altitude_rate_fps: float = Field(0.0, ge=-200.0, le=200.0,
                                     description="Altitude rate at the start: 0 at perilune, negative before it "
                                                 "(Apollo 11 at PDI: -2.2 ft/s [SP-4029]).")

    @model_validator(mode="after")
    def _apsides(self):
        if self.apolune_altitude_nmi * NMI < self.perilune_altitude_ft * FT:
            raise ValueError("apolune_altitude_nmi must not be below perilune_altitude_ft")
        return self


class NearCsmInitial(_Model):
    """The LEM near the CSM (rendezvous and docking views): position and velocity relative to
    the CSM in its LVLH frame (X up, Z along the CSM's horizontal velocity, Y = Z × X), the
    velocity as seen in that rotating frame (the Clohessy–Wiltshire convention); needs [csm]."""

    position_lvlh_m: tuple[float, float, float] = Field(description="LEM CG relative to the CSM, CSM LVLH axes.")
    velocity_lvlh_mps: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="LEM velocity relative to the CSM in the rotating CSM LVLH frame.")

    @model_validator(mode="after")
    def _near(self):
        if math.dist(self.position_lvlh_m, (0, 0, 0)) > 200_000.0:
            raise ValueError("position_lvlh_m must be within 200 km of the CSM")
        if math.dist(self.velocity_lvlh_mps, (0, 0, 0)) > 500.0:
            raise ValueError("velocity_lvlh_mps must be within 500 m/s of the CSM's")
        return self


class InterceptBurnoutInitial(_Model):
    """The LEM at burnout of the seed's direct ascent to intercept (sheet N, mode (a)): on the
    Lambert conic (lgc/lambert.py) from the burnout point to the CSM at ``lgc.intercept_time_s``
    (T_I, s from the epoch; the epoch is burnout), the burnout point at
    ``burnout_altitude_ft`` above R_M in the CSM's plane, ``transfer_angle_deg`` of central angle
    behind the CSM's position at T_I; plus burnout errors in the LEM's LVLH axes (up, cross,
    along the velocity). Needs [csm] and lgc.intercept_time_s."""

    transfer_angle_deg: float = Field(150.0, gt=10.0, lt=350.0, description="Central angle burnout → intercept.")
    burnout_altitude_ft: float = Field(60_000.0, ge=10_000.0, le=300_000.0, description="Burnout altitude above R_M.")
    position_error_lvlh_m: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="Burnout position error: up, cross, along (m).")
    velocity_error_lvlh_mps: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="Burnout velocity error: up, cross, along (m/s).")

    @model_validator(mode="after")
    def _small(self):
        if math.dist(self.position_error_lvlh_m, (0, 0, 0)) > 50_000.0:
            raise ValueError("position_error_lvlh_m must be within 50 km")
        if math.dist(self.velocity_error_lvlh_mps, (0, 0, 0)) > 100.0:
            raise ValueError("velocity_error_lvlh_mps must be within 100 m/s")
        return self


class InitialSection(_Model):
    orbit: OrbitInitial | None = None
    intercept_burnout: InterceptBurnoutInitial | None = None
    descent_orbit: DescentOrbitInitial | None = None
    state: StateInitial | None = None
    landed: LandedInitial | None = None
    near_csm: NearCsmInitial | None = None
    attitude: Attitude = Attitude()

    @model_validator(mode="after")
    def _one(self):
        n = sum(x is not None for x in (self.orbit, self.descent_orbit, self.state, self.landed, self.near_csm,
                                        self.intercept_burnout))
        if n != 1:
            raise ValueError("give exactly one of initial.orbit, initial.descent_orbit, initial.state, "
                             "initial.landed, initial.near_csm, initial.intercept_burnout")
        if self.landed is not None and self.attitude != Attitude():
            raise ValueError("initial.attitude: a landed LEM stands on its gear (the attitude comes from the "
                             "site); give the attitude of a start in flight only")
        return self


class CsmSitePass(_Model):
    """The CSM on a circular orbit whose ground track crosses a site (default: the landed site)
    heading ``azimuth_deg`` at ``time_over_site_s`` (the Moon turns under the orbit meanwhile)."""

    altitude_nmi: float = Field(60.0, gt=5.0, le=500.0, description="Circular orbit altitude above R_M.")
    latitude_deg: float | None = Field(None, ge=-90.0, le=90.0, description="Site latitude (default: initial.landed).")
    longitude_deg: float | None = Field(None, ge=-180.0, le=360.0,
                                        description="Site east longitude (default: initial.landed).")
    azimuth_deg: float = Field(-90.0, ge=-360.0, le=360.0, description="Heading over the site (from north; -90: west).")
    time_over_site_s: float = Field(ge=-30 * 86400.0, le=30 * 86400.0,
                                    description="When the CSM is over the site (s from the epoch; negative: before).")


class CsmAttitudeSection(_Model):
    """The CSM's attitude hold (vehicle/csm.py CSM-1 … CSM-3) and the body-fixed points on it. The
    angles give the body relative to the CSM's LVLH (X up, Z along the horizontal velocity) in the
    LEM's FDAI order (pitch about Y, yaw, roll); in inertial hold, that attitude at the epoch held."""

    mode: Literal["inertial", "local-horizontal"] = Field(
        "local-horizontal", description="inertial: the attitude of the epoch held in inertial space; "
                                        "local-horizontal: held in the LVLH frame, turning at the orbital rate.")
    pitch_deg: float = Field(180.0, ge=-180.0, le=180.0,
                             description="About LVLH Y, first (180: body +X, the CM apex, toward the Moon).")
    yaw_deg: float = Field(0.0, ge=-90.0, le=90.0, description="About the new Z, second.")
    roll_deg: float = Field(0.0, ge=-180.0, le=180.0, description="About the new X, third.")
    transponder_offset_m: tuple[float, float, float] = Field(
        (4.0, 0.0, 1.9), description="RR transponder antenna from the CSM's centre, CSM body axes (chosen: the "
                                     "CM's aft rim; vehicle/csm.py).")
    docking_target_offset_m: tuple[float, float, float] = Field(
        (7.5, 0.0, 0.0), description="Docking target (probe tip) from the CSM's centre, CSM body axes (chosen).")

    @model_validator(mode="after")
    def _offsets(self):
        for name in ("transponder_offset_m", "docking_target_offset_m"):
            if math.dist(getattr(self, name), (0, 0, 0)) > 20.0:
                raise ValueError(f"{name} must be within 20 m of the CSM's centre")
        return self


class CsmSection(_Model):
    orbit: OrbitInitial | None = None
    site_pass: CsmSitePass | None = None
    attitude: CsmAttitudeSection | None = Field(
        None, description="The CSM's attitude hold and its transponder and docking target (none: a point CSM).")

    @model_validator(mode="after")
    def _one(self):
        if (self.orbit is None) == (self.site_pass is None):
            raise ValueError("give exactly one of csm.orbit and csm.site_pass")
        return self


class VisualSection(_Model):
    """Sheet J visual-system constants (``lemsim.displays.visual.VisualParams``) by dotted path."""

    params: dict[str, float | list[float] | list[list[float]]] = Field(
        default_factory=dict,
        description='VisualParams leaves by dotted path, e.g. "la_window" = 1 or "csm_attitude_mode" = 0.')


class ImuSection(_Model):
    """Sheet L set-up: the desired platform and any IMU/PSA/CDU parameter by its dotted path."""

    refsmmat: Literal["lvlh", "m-frame", "body", "landing-site", "ascent"] = Field(
        "lvlh", description="Desired platform c_ij at the epoch: local vertical (X up, Z downrange), "
                            "the M-frame axes, the initial body axes, the descent guidance frame "
                            "(X through the landing site at the nominal landing time, Z downrange; "
                            "needs an [lgc] section or initial.descent_orbit), or the LGC's ascent "
                            "REFSMMAT of its pre-launch computations (N-PL10: X through the site at the "
                            "planned lift-off, Z downrange in the CSM plane; needs [lgc] program 'ascent').")
    initial_misalignment_arcsec: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="Platform error at the epoch: (θ, ψ, φ) about platform Y, Z, X.")
    params: dict[str, ParamValue] = Field(
        default_factory=dict,
        description='ImuParams leaves by dotted path, e.g. "gyro.fixed_drift_meru" = [1.5, 0, 0].')

    @model_validator(mode="after")
    def _limits(self):
        if max(abs(a) for a in self.initial_misalignment_arcsec) > 180.0 * 3600.0:
            raise ValueError("initial_misalignment_arcsec must be within ±648,000 (±180°)")
        return self


class Burn(_Model):
    engine: Literal["DPS", "APS", "RCS+X"] = Field(description="Engine of the burn.")
    start_s: float = Field(ge=0.0, description="Ignition time from the epoch.")
    duration_s: float = Field(gt=0.0, le=3600.0, description="Longest the burn may last.")
    throttle: float = Field(1.0, ge=0.0, le=1.0, description="DPS throttle fraction of rated thrust.")
    cutoff_delta_v_mps: float | None = Field(None, gt=0.0, le=10_000.0,
                                             description="Stop when the burn's |F/m| dt reaches this.")


class StateVectorError(_Model):
    """Error of the LGC's state-vector load at the epoch: components along the local vertical
    (up), the horizontal velocity direction (downrange) and crossrange = downrange × up (to the
    right of the flight direction)."""

    radial_m: float = Field(0.0, ge=-20_000.0, le=20_000.0, description="Position error, up.")
    downrange_m: float = Field(0.0, ge=-50_000.0, le=50_000.0, description="Position error, downrange.")
    crossrange_m: float = Field(0.0, ge=-50_000.0, le=50_000.0, description="Position error, crossrange.")
    radial_rate_mps: float = Field(0.0, ge=-50.0, le=50.0, description="Velocity error, up.")
    downrange_rate_mps: float = Field(0.0, ge=-50.0, le=50.0, description="Velocity error, downrange.")
    crossrange_rate_mps: float = Field(0.0, ge=-50.0, le=50.0, description="Velocity error, crossrange.")


class LgcSection(_Model):
    """The LGC program (powered descent, sheet M) flying the LEM closed loop.

    Site, approach azimuth and nominal landing time default to those of
    ``initial.descent_orbit``."""

    enabled: bool = Field(True, description="Run the LGC (false: the run is exactly as without [lgc]).")
    program: Literal["descent", "doi", "ascent", "rendezvous"] = Field(
        "descent", description="LGC program: powered descent (PDI to touchdown), Hohmann descent orbit "
                               "insertion (DOI burn to the target perilune, then coast), powered ascent "
                               "from the surface (sheet N: lift-off at ascent_ignition_time_s to cut-off), or "
                               "rendezvous (program 3 from the start: RR navigation, midcourse and terminal "
                               "guidance to station-keeping; needs [csm] and intercept_time_s).")
    rendezvous_program: bool = Field(
        True, description="Load program 3 (rendezvous) where there is a [csm] and a T_I: it starts by itself "
                          "after a mode-(a) ascent cut-off, or at once with program = 'rendezvous'.")
    rendezvous_params: dict[str, ParamValue] = Field(
        default_factory=dict,
        description='Program 3 pad loads (lgc.rendezvous.RendezvousParams) by dotted path, e.g. '
                    '"gates_m" = [8000.0, 3000.0, 1000.0].')
    rendezvous_radar_params: dict[str, ParamValue] = Field(
        default_factory=dict,
        description='Rendezvous-radar hardware (sensors.rendezvous_radar.RrParams) by dotted path, e.g. '
                    '"range_bias_m" = 10.0.')
    ascent_ignition_time_s: float = Field(0.0, ge=0.0, le=30 * 86400.0,
                                          description="Ascent: lift-off (staging and APS ignition), s from the epoch.")
    ascent_mode: Literal["insertion", "intercept"] = Field(
        "insertion", description="Ascent / abort targets: (b) fixed insertion targets, or (a) the seed's direct "
                                 "ascent to intercept the CSM at intercept_time_s (Lambert every cycle; needs [csm]).")
    ascent_target_altitude_ft: float = Field(60_000.0, ge=10_000.0, le=300_000.0,
                                             description="Ascent: burnout altitude above the LGC's site radius "
                                                         "(Apollo 11 P12: 60,000 ft).")
    ascent_target_radial_rate_fps: float = Field(19.5, ge=-200.0, le=500.0,
                                                 description="Ascent: burnout radial rate (Apollo 11 P12: +19.5 ft/s).")
    ascent_target_horizontal_speed_fps: float = Field(5_509.5, ge=4_000.0, le=7_000.0,
                                                      description="Ascent: burnout inertial horizontal speed "
                                                                  "(Apollo 11 P12: 5,509.5 ft/s).")
    intercept_time_s: float | None = Field(None, gt=0.0, le=30 * 86400.0,
                                           description="Mode (a): the intercept time T_I (s from the epoch).")
    ascent_launch_window: bool = Field(
        False, description="Program 2's pre-launch computations (sheet N, lgc/ascent_prelaunch.py): the LGC "
                           "scans the direct launch window and lifts off at its centre (not before "
                           "ascent_ignition_time_s) with T_I from the window, instead of the given "
                           "ascent_ignition_time_s and intercept_time_s (needs [csm]).")
    abort_time_s: float | None = Field(None, ge=0.0, le=30 * 86400.0,
                                       description="Crew pushes ABORT (continue on the DPS, ascent guidance) at this time.")
    abort_stage_time_s: float | None = Field(None, ge=0.0, le=30 * 86400.0,
                                             description="Crew pushes ABORT STAGE (stage, APS, ascent guidance) at this time.")
    doi_perilune_altitude_ft: float = Field(50_000.0, ge=5_000.0, le=600_000.0,
                                            description="DOI: target perilune altitude, 180° past the burn.")
    doi_ignition_time_s: float = Field(0.0, ge=0.0, le=30 * 86400.0, description="DOI: ignition time (s from the epoch).")
    doi_throttle_initial: float = Field(0.10, ge=0.10, le=0.60,
                                        description="DOI: DPS throttle for the first doi_initial_duration_s.")
    doi_initial_duration_s: float = Field(15.0, ge=0.0, le=600.0, description="DOI: duration of the initial throttle.")
    doi_throttle: float = Field(0.40, ge=0.10, le=0.60, description="DOI: DPS throttle after that, to cut-off.")
    guidance_law: Literal["seed", "flown"] = Field(
        "seed", description="Powered descent law: the seed's sheet-M linear-acceleration law, or the flown "
                            "(Apollo 11, Luminary 099) quadratic target-referenced law with its pad load.")
    lr_mixing: Literal["seed", "flown"] | None = Field(
        None, description="Landing-radar / IMU mixing: the seed's sheet-M schedule (weights W_h, W_v from 15,000 ft, "
                          "every 8 s) or the flown program's (Luminary 099: every 2 s, W = 0.35 (1 − h/50,000 ft), "
                          "velocity below 2,000 ft/s); none: the one of guidance_law.")
    lr_update_permit_time_s: float | None = Field(
        None, ge=0.0, le=30 * 86400.0,
        description="The crew keys V57 (permit landing-radar updates) at this time; the flown mixing updates the "
                    "state vector only after it (none: permitted from the start). Apollo 11: PDI + 340 s.")
    pdi_time_s: float = Field(0.0, ge=0.0, le=30 * 86400.0, description="Powered descent initiation (s from the epoch).")
    site_latitude_deg: float | None = Field(None, ge=-90.0, le=90.0, description="Targeted landing site latitude.")
    site_longitude_deg: float | None = Field(None, ge=-180.0, le=360.0, description="Targeted site east longitude.")
    approach_azimuth_deg: float | None = Field(None, ge=-360.0, le=360.0,
                                               description="Approach heading over the site (from north).")
    nominal_landing_time_s: float | None = Field(None, gt=0.0, le=30 * 86400.0,
                                                 description="Nominal landing time (REFSMMAT epoch, s from the epoch).")
    landing_radar: bool = Field(True, description="Landing radar on (false: failed, no LR data).")
    initial_altitude_error_m: float = Field(0.0, ge=-20_000.0, le=20_000.0,
                                            description="Error of the LGC's initial altitude (state-vector load).")
    redesignation_time_s: float | None = Field(None, ge=0.0, le=30 * 86400.0,
                                               description="Crew landing-site redesignation time (phase 2 only).")
    redesignation_downrange_m: float = Field(0.0, ge=-5_000.0, le=5_000.0,
                                             description="New site relative to the old: downrange.")
    redesignation_crossrange_m: float = Field(0.0, ge=-5_000.0, le=5_000.0,
                                              description="New site relative to the old: crossrange (right).")
    manual_rod_below_altitude_ft: float | None = Field(None, gt=0.0, le=10_000.0,
                                                       description="Crew takes the rate-of-descent mode below this LGC altitude.")
    rod_sink_rate_fps: float = Field(3.0, gt=0.0, le=30.0, description="Sink rate the crew clicks the ROD switch toward.")
    face_down_until_s: float | None = Field(None, ge=0.0, le=30 * 86400.0,
                                            description="Crew holds the LEM face-down (windows to the surface) until "
                                                        "this time, then yaws face-up (none: face-up throughout).")
    initial_mass_error_kg: float = Field(0.0, ge=-2_000.0, le=2_000.0,
                                         description="Error of the LGC's pad-loaded initial mass.")
    state_vector_error: StateVectorError = Field(
        default_factory=lambda: StateVectorError(),
        description="Error of the state vector loaded into the LGC (local vertical axes at the epoch).")
    params: dict[str, ParamValue] = Field(
        default_factory=dict,
        description='LgcParams leaves by dotted path (the LGC\'s pad loads), e.g. "trim_s" = 26.0.')
    landing_radar_params: dict[str, ParamValue] = Field(
        default_factory=dict,
        description='Landing-radar hardware (LandingRadarParams) by dotted path, e.g. '
                    '"dropout_probability" = 0.1.')
    crew_params: dict[str, ParamValue] = Field(
        default_factory=dict,
        description='The scripted crew (sim.crew.CrewParams) by dotted path, e.g. '
                    '"engine_stop_delay_s" = 2.0; applied after the fields above.')


class MissionSection(_Model):
    """The whole LEM mission in one run (sim/mission.py, lgc/surface.py): the LGC's descent program
    ends at touchdown, program 2's pre-launch plans the lift-off in the launch window after the
    surface stay, program 3 runs after the cut-off; the stay is skipped forward in time. Needs
    [lgc] with ascent_mode = 'intercept', ascent_launch_window = true and a [csm] section; with
    program = 'descent' (from PDI) or program = 'ascent' and initial.landed (the skip alone)."""

    surface_stay_h: float = Field(
        21.6, ge=0.0, le=72.0,
        description="Shortest surface stay, touchdown to lift-off: the pre-launch plans the lift-off at the first "
                    "launch-window centre after it (Apollo 11: 21 h 36 min). Program 'ascent': unused (the "
                    "lift-off is planned from lgc.ascent_ignition_time_s).")
    skip_stay: bool = Field(True, description="Skip the stay forward in time (one frame) to lead_s before the "
                                              "planned lift-off; false: fly it frame by frame.")
    lead_s: float = Field(60.0, ge=10.0, le=7200.0,
                          description="Flown surface time left between the skip and the planned lift-off.")
    realign_to_ascent: bool = Field(True, description="At the skip, realign the platform on the LGC's ascent "
                                                      "REFSMMAT (N-PL10; false: on the REFSMMAT in force).")
    realign_misalignment_arcsec: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="Residual platform error of that realignment: (θ, ψ, φ) about platform Y, Z, X.")

    @model_validator(mode="after")
    def _limits(self):
        if max(abs(a) for a in self.realign_misalignment_arcsec) > 3600.0:
            raise ValueError("realign_misalignment_arcsec must be within ±3,600 (±1°)")
        return self


class TerrainSection(_Model):
    """The true terrain under the landing radar and the touchdown detection (built into one
    height grid at set-up, lemsim.world.terrain): the reference sphere, a height profile along a
    great circle from a CSV file, or a seeded crater field."""

    kind: Literal["sphere", "profile", "craters"] = Field(
        "sphere", description="sphere: R_M everywhere; profile: heights along a great circle from "
                              "profile_csv; craters: a seeded field of simple craters.")
    profile_csv: str | None = Field(
        None, description="profile: CSV 'distance_m,height_m' (distance along the great circle from the "
                          "start); a path (relative to the scenario file) or a shipped profile name, e.g. "
                          "'apollo11_approach_synthetic.csv' (synthetic, see its header).")
    start_latitude_deg: float | None = Field(None, ge=-85.0, le=85.0, description="profile: latitude of distance 0.")
    start_longitude_deg: float | None = Field(None, ge=-180.0, le=360.0, description="profile: east longitude of distance 0.")
    azimuth_deg: float | None = Field(None, ge=-360.0, le=360.0,
                                      description="profile: heading of the great circle at the start (from north, east +).")
    half_width_m: float = Field(5_000.0, gt=0.0, le=50_000.0,
                                description="profile: heights hold this far across the track, then fall to 0 at twice it.")
    seed: int = Field(0, ge=0, description="craters: seed of the crater population (same seed, same field).")
    center_latitude_deg: float | None = Field(None, ge=-85.0, le=85.0,
                                              description="craters: field centre latitude (default: the landing site).")
    center_longitude_deg: float | None = Field(None, ge=-180.0, le=360.0,
                                               description="craters: field centre east longitude (default: the landing site).")
    half_size_m: float = Field(5_000.0, gt=0.0, le=50_000.0, description="craters: the field is the square ± this.")
    density_per_km2: float = Field(20.0, ge=0.0, le=10_000.0,
                                   description="craters: mean number of craters (diameter_min_m to diameter_max_m) per km².")
    diameter_min_m: float = Field(20.0, ge=1.0, le=10_000.0, description="craters: smallest diameter.")
    diameter_max_m: float = Field(1_000.0, ge=1.0, le=20_000.0, description="craters: largest diameter.")
    cumulative_index: float = Field(2.0, ge=0.5, le=5.0,
                                    description="craters: b of the cumulative size distribution N(>D) ∝ D^-b.")
    depth_to_diameter: float = Field(0.196, gt=0.0, le=0.5,
                                     description="craters: rim-crest-to-floor depth / D (fresh simple craters 0.196, Pike 1977).")
    rim_to_diameter: float = Field(0.036, ge=0.0, le=0.2, description="craters: rim height / D (0.036, Pike 1977).")
    spacing_m: float | None = Field(None, ge=1.0, le=5_000.0,
                                    description="Grid spacing (default 100 m for a profile, 20 m for craters).")

    @model_validator(mode="after")
    def _needs(self):
        if self.kind == "profile":
            missing = [n for n in ("profile_csv", "start_latitude_deg", "start_longitude_deg", "azimuth_deg")
                       if getattr(self, n) is None]
            if missing:
                raise ValueError(f"kind = 'profile' needs {', '.join('world.terrain.' + m for m in missing)}")
        if self.kind == "craters" and self.diameter_max_m <= self.diameter_min_m:
            raise ValueError("world.terrain.diameter_max_m must be greater than diameter_min_m")
        return self


class WorldSection(_Model):
    """The true Moon: gravity and terrain (the LGC keeps its own spherical models)."""

    gravity: Literal["j2c22", "spherical"] = Field(
        "j2c22", description="Truth gravity: point mass plus GRAIL GL0660B J2 and C22 turning with the Moon, "
                             "or the point mass alone (lemsim.world.gravity).")
    j2: float | None = Field(None, ge=0.0, le=0.01, description="Override of J2 (unnormalised; GL0660B 2.0321572e-4).")
    c22: float | None = Field(None, ge=-0.01, le=0.01, description="Override of C22 (unnormalised; GL0660B 2.2381841e-5).")
    terrain: TerrainSection = TerrainSection()


class Scenario(_Model):
    name: str = Field(pattern=r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$", max_length=64,
                      description="Run name: a plain name (letters, digits, _ . -, not starting with "
                                  ". or -); outputs go to OUT/<name>/.")
    description: str = Field("", description="One line shown in the report.")
    epoch_utc: str = Field(description="Epoch of t = 0, ISO UTC, e.g. 1969-07-20T20:05:05.")
    run: RunSection = RunSection()
    vehicle: VehicleSection = VehicleSection()
    initial: InitialSection
    csm: CsmSection | None = None
    imu: ImuSection = ImuSection()
    burns: list[Burn] = Field(default_factory=list, max_length=32)
    alignment: AlignmentSection | None = None
    lgc: LgcSection | None = None
    world: WorldSection = WorldSection()
    visual: VisualSection = VisualSection()
    events: list[EventSpec] = Field(default_factory=list, max_length=256,
                                    description="Events: at a time or on a telemetry condition, insert or "
                                                "remove a malfunction, set parameters or apply crew inputs "
                                                "(sim/scenario_events.py).")
    crew: CrewSection = CrewSection()
    mission: MissionSection | None = Field(
        None, description="The whole LEM mission in one run: the surface stay and its time skip (sim/mission.py).")
    dispersions: DispersionsSection | None = Field(
        None, description="Monte Carlo dispersions (lemsim montecarlo; a single run flies the nominal values).")

    @model_validator(mode="after")
    def _near_csm(self):
        if self.initial.near_csm is not None and self.csm is None:
            raise ValueError("initial.near_csm needs a [csm] section")
        if self.initial.intercept_burnout is not None and (
                self.csm is None or self.lgc is None or self.lgc.intercept_time_s is None):
            raise ValueError("initial.intercept_burnout needs a [csm] section and lgc.intercept_time_s")
        if self.lgc is not None and self.lgc.program == "rendezvous" and (
                self.csm is None or self.lgc.intercept_time_s is None):
            raise ValueError("lgc.program = 'rendezvous' needs a [csm] section and lgc.intercept_time_s")
        return self

    @model_validator(mode="after")
    def _lgc_site(self):
        need = self.imu.refsmmat == "landing-site" or self.lgc is not None
        if self.initial.landed is not None and self.lgc is not None and self.lgc.program == "ascent":
            need = False                  # the site is the landed one (lift-off time, CSM heading)
        if self.lgc is not None and self.lgc.ascent_mode == "intercept" and (
                self.csm is None or (self.lgc.intercept_time_s is None and not self.lgc.ascent_launch_window)):
            raise ValueError("lgc.ascent_mode = 'intercept' needs a [csm] section and lgc.intercept_time_s "
                             "(or lgc.ascent_launch_window = true)")
        if self.lgc is not None and self.lgc.ascent_launch_window and self.mission is None and (
                self.csm is None or self.lgc.program != "ascent" or self.initial.landed is None):
            raise ValueError("lgc.ascent_launch_window needs program = 'ascent', initial.landed and a [csm] section")
        if self.mission is not None:
            l = self.lgc
            if l is None or self.csm is None or l.ascent_mode != "intercept" or not l.ascent_launch_window:
                raise ValueError("[mission] needs [lgc] with ascent_mode = 'intercept', ascent_launch_window = true "
                                 "and a [csm] section")
            if not ((l.program == "descent" and self.initial.landed is None)
                    or (l.program == "ascent" and self.initial.landed is not None)):
                raise ValueError("[mission] needs lgc.program = 'descent' (from PDI) or lgc.program = 'ascent' "
                                 "with initial.landed")
            if self.run.stop_on_touchdown:
                raise ValueError("[mission] needs run.stop_on_touchdown = false (the run goes on after the landing)")
        if self.imu.refsmmat == "ascent" and (
                self.lgc is None or self.lgc.program != "ascent" or self.csm is None or self.initial.landed is None):
            raise ValueError("imu.refsmmat = 'ascent' needs [lgc] program = 'ascent', initial.landed and a [csm] section")
        if need and self.initial.descent_orbit is None:
            l = self.lgc
            if l is None or l.site_latitude_deg is None or l.site_longitude_deg is None \
                    or l.nominal_landing_time_s is None:
                raise ValueError("imu.refsmmat = 'landing-site' and [lgc] need the site and the nominal "
                                 "landing time: give lgc.site_latitude_deg, lgc.site_longitude_deg and "
                                 "lgc.nominal_landing_time_s, or initial.descent_orbit")
        return self

    @model_validator(mode="after")
    def _alignment_start(self):
        a = self.alignment
        if a is not None:
            landed = self.initial.landed is not None
            if a.procedure == "surface" and not landed:
                raise ValueError("alignment.procedure = 'surface' needs the LEM landed ([initial.landed])")
            if a.procedure == "orbit" and landed:
                raise ValueError("alignment.procedure = 'orbit' needs the LEM in free fall "
                                 "([initial.orbit], [initial.descent_orbit] or [initial.state])")
        return self

    @model_validator(mode="after")
    def _epoch(self):
        try:
            Epoch.from_utc_iso(self.epoch_utc)
        except Exception as exc:  # noqa: BLE001 - reported with the field name
            raise ValueError(f"epoch_utc {self.epoch_utc!r} is not an ISO UTC time: {exc}") from exc
        return self


_UNION_MEMBER = re.compile(r"^(float|int|str|bool|list\[.*\]|dict\[.*\]|tuple\[.*\]|function-.*|"
                           r"literal\[.*\])$")


def _loc(loc) -> str:
    """Dotted field name of a pydantic error location, without the union-member tags."""
    parts = [str(x) for x in loc if not (isinstance(x, str) and _UNION_MEMBER.match(x))]
    return ".".join(parts) or "(top level)"


def _format(exc: ValidationError, source: str) -> str:
    lines = [f"scenario {source} is invalid:"]
    seen: set[str] = set()
    for e in exc.errors():
        loc = _loc(e["loc"])
        if loc in seen:            # one line per field (a union reports each member)
            continue
        seen.add(loc)
        got = e.get("input")
        got_s = "" if isinstance(got, dict) else f" (got {got!r})"
        msg = e["msg"].removeprefix("Value error, ")
        lines.append(f"  {loc}: {msg}{got_s}")
    return "\n".join(lines)


def _json_default(obj):
    """TOML dates and times as ISO strings, numpy scalars and arrays as numbers and lists."""
    if isinstance(obj, (datetime.datetime, datetime.date, datetime.time)):
        return obj.isoformat()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"{type(obj).__name__} is not a scenario value")


def _non_finite(obj, path: str):
    """Dotted paths of non-finite floats anywhere in a validated model (a catch-all for sections
    whose own model does not refuse them)."""
    if isinstance(obj, float):
        return [] if math.isfinite(obj) else [path]
    if isinstance(obj, BaseModel):
        return [q for k in type(obj).model_fields for q in _non_finite(getattr(obj, k), f"{path}.{k}".lstrip("."))]
    if isinstance(obj, dict):
        return [q for k, v in obj.items() for q in _non_finite(v, f"{path}.{k}")]
    if isinstance(obj, (list, tuple)):
        return [q for i, v in enumerate(obj) for q in _non_finite(v, f"{path}.{i}")]
    return []


def parse(data: dict, source: str = "<dict>") -> Scenario:
    """Validate a scenario dict; raises ``ScenarioError`` naming every bad field.

    Validation is strict: a boolean is not a number, a string is not a float, a float is not an
    integer, and every float must be finite."""
    if not isinstance(data, dict):
        raise ScenarioError(f"scenario {source} is invalid: expected a table of fields, got "
                            f"{type(data).__name__}")
    try:
        text = json.dumps(data, default=_json_default)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"scenario {source} is invalid: {exc}") from None
    try:
        scn = Scenario.model_validate_json(text, strict=True)
    except ValidationError as exc:
        raise ScenarioError(_format(exc, source)) from None
    bad = _non_finite(scn, "")
    if bad:
        raise ScenarioError(f"scenario {source} is invalid:\n" +
                            "\n".join(f"  {b}: must be a finite number (not NaN or infinity)" for b in bad))
    return scn


def builtin_names() -> list[str]:
    root = resources.files("lemsim") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def _read_file(path: Path) -> str:
    if path.is_dir():
        raise ScenarioError(f"scenario {path} is a directory; give a TOML file or a built-in name "
                            f"({', '.join(builtin_names())})")
    if not path.exists():
        raise ScenarioError(f"scenario file {path} does not exist")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"scenario file {path} cannot be read: {exc.strerror or exc}") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise ScenarioError(f"scenario file {path} is not UTF-8 text (byte 0x{raw[exc.start]:02x} "
                            f"on line {line}); save it as UTF-8") from None


_TOML_AT = re.compile(r"\(at line (\d+), column (\d+)\)")


def _toml_error(exc: tomllib.TOMLDecodeError, text: str, source: str) -> ScenarioError:
    """The decoder's message with the offending line, and the key when it is given twice."""
    msg = str(exc)
    m = _TOML_AT.search(msg)
    line = ""
    if m:
        n = int(m.group(1))
        lines = text.splitlines()
        line = lines[n - 1].strip() if 0 < n <= len(lines) else ""
        if "Cannot overwrite a value" in msg or "Cannot declare" in msg:
            key = re.match(r"^\[*\s*([^=\]]+?)\s*(=|\])", line)
            if key:
                return ScenarioError(f"scenario {source} is not valid TOML: key {key.group(1)!r} is given "
                                     f"twice (line {n}: {line})")
    extra = f": {line}" if line else ""
    return ScenarioError(f"scenario {source} is not valid TOML: {msg}{extra}")


def load(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name, or a TOML file by path.

    A name is looked up only among the built-in scenarios (``builtin_names()``) and wins over a
    file or folder of the same name; anything that looks like a path (a ``Path``, a ``.toml``
    suffix, a separator) or names an existing file is a file."""
    s = str(name_or_path)
    path = Path(name_or_path)
    looks_like_path = isinstance(name_or_path, Path) or path.suffix == ".toml" or "/" in s or "\\" in s
    if not looks_like_path and s in builtin_names():     # a built-in wins over a folder of that name
        text, source = (resources.files("lemsim") / "scenarios" / f"{s}.toml").read_text(), f"{s} (built-in)"
    elif looks_like_path or path.exists():
        text, source = _read_file(path), str(path)
    else:
        near = difflib.get_close_matches(s, builtin_names(), n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise ScenarioError(f"no built-in scenario {s!r}{hint} (built-in: {', '.join(builtin_names())}; "
                            "a file needs a path ending in .toml)")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _toml_error(exc, text, source) from None
    if not source.endswith("(built-in)"):
        _absolute_profile_path(data, path.parent)
    return parse(data, source)


def _absolute_profile_path(data: dict, base: Path) -> None:
    """A profile_csv relative to the scenario file's folder becomes absolute (in place)."""
    terr = data.get("world", {}).get("terrain", {}) if isinstance(data.get("world"), dict) else {}
    name = terr.get("profile_csv") if isinstance(terr, dict) else None
    if isinstance(name, str) and not Path(name).is_absolute() and (base / name).is_file():
        terr["profile_csv"] = str((base / name).resolve())


@dataclasses.dataclass(frozen=True)
class Built:
    """A scenario made ready to run."""

    scenario: Scenario
    epoch: Epoch
    params: SimParams
    state: SimState
    config: RunConfig


def _orbit_state(o: OrbitInitial, s_from_m0: np.ndarray, mu: float):
    r_s, v_s = state_from_apsides(
        moon.RADIUS_M + o.periapsis_altitude_nmi * NMI, moon.RADIUS_M + o.apoapsis_altitude_nmi * NMI,
        o.inclination_deg * DEG, o.raan_deg * DEG, o.arg_periapsis_deg * DEG,
        o.true_anomaly_deg * DEG, mu)
    return s_from_m0.T @ np.asarray(r_s), s_from_m0.T @ np.asarray(v_s)


def _site_geometry(lat_deg, lon_deg, az_deg, t_land, rotation):
    """Site up and approach heading in S, and both in M at the landing time ``t_land``."""
    lat, lon = lat_deg * DEG, lon_deg * DEG
    up_s = np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)])
    east_s = np.array([-math.sin(lon), math.cos(lon), 0.0])
    north_s = np.cross(up_s, east_s)
    az = az_deg * DEG
    heading_s = math.cos(az) * north_s + math.sin(az) * east_s
    a_land = np.asarray(_jit(moon.s_from_m_at)(rotation, t_land))
    return up_s, heading_s, a_land.T @ up_s, a_land.T @ heading_s


def _lgc_site(scn: "Scenario"):
    """(lat, lon, azimuth, nominal landing time) of the LGC's site."""
    l, d = scn.lgc, scn.initial.descent_orbit
    pick = lambda a, b: a if a is not None else b  # noqa: E731
    lat = pick(l.site_latitude_deg if l else None, d.site_latitude_deg if d else None)
    lon = pick(l.site_longitude_deg if l else None, d.site_longitude_deg if d else None)
    az = pick(l.approach_azimuth_deg if l else None, d.approach_azimuth_deg if d else -90.0)
    t_land = pick(l.nominal_landing_time_s if l else None, d.landing_time_s if d else None)
    ld = scn.initial.landed
    if ld is not None and l is not None and l.program == "ascent":
        # the ascent platform (pre-launch): X through the landed site at lift-off, Z along the
        # CSM's heading over the site (the surface alignment put the platform there)
        lat = pick(lat, ld.latitude_deg)
        lon = pick(lon, ld.longitude_deg)
        sp = scn.csm.site_pass if scn.csm is not None else None
        az = pick(l.approach_azimuth_deg, sp.azimuth_deg if sp is not None else ld.heading_deg)
        t_land = pick(l.nominal_landing_time_s, l.ascent_ignition_time_s)
    return lat, lon, az, t_land


def _csm_site_pass_state(scn: "Scenario", rotation, mu: float):
    """The CSM at the epoch on the circular orbit of ``csm.site_pass`` (M axes)."""
    sp = scn.csm.site_pass
    ld = scn.initial.landed
    lat = sp.latitude_deg if sp.latitude_deg is not None else (ld.latitude_deg if ld else None)
    lon = sp.longitude_deg if sp.longitude_deg is not None else (ld.longitude_deg if ld else None)
    if lat is None or lon is None:
        raise ScenarioError("csm.site_pass: give latitude_deg and longitude_deg (no landed site to default to)")
    _, _, u, h = _site_geometry(lat, lon, sp.azimuth_deg, sp.time_over_site_s, rotation)
    n = np.cross(u, h)
    n /= np.linalg.norm(n)
    radius = moon.RADIUS_M + sp.altitude_nmi * NMI
    speed = math.sqrt(mu / radius)
    phi = -speed / radius * sp.time_over_site_s            # central angle from the site at the epoch
    x, y = u, np.cross(n, u)
    return radius * (math.cos(phi) * x + math.sin(phi) * y), speed * (-math.sin(phi) * x + math.cos(phi) * y)


def landing_site_refsmmat(lat_deg, lon_deg, az_deg, t_land, rotation):
    """The descent platform G (lgc/descent.py): X through the site at the nominal landing time,
    Z along the approach heading there, Y = Z × X."""
    _, _, u, h = _site_geometry(lat_deg, lon_deg, az_deg, t_land, rotation)
    return np.stack([u, np.cross(h, u), h])


def _descent_orbit_state(d: DescentOrbitInitial, rotation, mu: float):
    """Perilune state of the descent orbit through the site (see ``DescentOrbitInitial``)."""
    _, _, u_site, h_site = _site_geometry(d.site_latitude_deg, d.site_longitude_deg,
                                          d.approach_azimuth_deg, d.landing_time_s, rotation)
    normal = np.cross(u_site, h_site)
    normal /= np.linalg.norm(normal)
    back = -d.pdi_range_deg * DEG           # rotate the site direction back along the orbit
    u0 = math.cos(back) * u_site + math.sin(back) * np.cross(normal, u_site)
    rp = moon.RADIUS_M + d.perilune_altitude_ft * FT
    ra = moon.RADIUS_M + d.apolune_altitude_nmi * NMI
    if ra < rp:
        raise ScenarioError("initial.descent_orbit: apolune_altitude_nmi is below the perilune altitude")
    # the start at true anomaly ν where ḣ = √(μ/p) e sin ν (ν < 0: before perilune)
    e = (ra - rp) / (ra + rp)
    pl = rp * (1.0 + e)
    vc = math.sqrt(mu / pl)
    if e <= 0.0 and d.altitude_rate_fps != 0.0:
        raise ScenarioError("initial.descent_orbit.altitude_rate_fps: a circular orbit has no altitude rate")
    sin_nu = 0.0 if e <= 0.0 else d.altitude_rate_fps * FT / (vc * e)
    if abs(sin_nu) > 1.0:
        raise ScenarioError(f"initial.descent_orbit.altitude_rate_fps: {d.altitude_rate_fps} ft/s exceeds the "
                            f"orbit's largest radial rate {vc * e / FT:.1f} ft/s")
    nu = math.asin(sin_nu)
    r0 = pl / (1.0 + e * math.cos(nu))
    return u0 * r0, np.cross(normal, u0) * vc * (1.0 + e * math.cos(nu)) + u0 * vc * e * sin_nu


def _intercept_burnout_state(ib: "InterceptBurnoutInitial", csm_r, csm_v, t_i: float, mu: float):
    """Burnout on the Lambert conic to the CSM at T_I (``InterceptBurnoutInitial``)."""
    from lemsim.lgc.kepler import kepler_universal
    from lemsim.lgc.lambert import lambert
    r_ci, _ = _jit(kepler_universal)(jnp.asarray(csm_r, jnp.float64), jnp.asarray(csm_v, jnp.float64),
                                     jnp.asarray(t_i, jnp.float64), mu)
    r_ci = np.asarray(r_ci)
    h = np.cross(csm_r, csm_v)
    h = h / np.linalg.norm(h)
    u = r_ci / np.linalg.norm(r_ci)
    a = -ib.transfer_angle_deg * DEG                    # behind the intercept point along the motion
    u_bo = math.cos(a) * u + math.sin(a) * np.cross(h, u)
    r_bo = u_bo * (moon.RADIUS_M + ib.burnout_altitude_ft * FT)
    sol = _jit(lambert)(jnp.asarray(r_bo), jnp.asarray(r_ci), jnp.asarray(float(t_i)), mu, jnp.asarray(h))
    if float(sol.valid) < 0.5:
        raise ScenarioError("initial.intercept_burnout: no Lambert transfer to the CSM at lgc.intercept_time_s")
    v_bo = np.asarray(sol.v1_mps)
    lv = lvlh_from_m_np(r_bo, v_bo)                     # rows up, cross, along
    return r_bo + lv.T @ np.asarray(ib.position_error_lvlh_m), v_bo + lv.T @ np.asarray(ib.velocity_error_lvlh_mps)


def _lgc_build(scn, rotation, mp, r, vel, g, refsmmat, imu0, csm_r=None, csm_v=None):
    """LgcParams, the radar hardware, the crew's plan and the initial LGC, sensor and crew states
    of the [lgc] section."""
    lp, radar, crew_p = _lgc_params(scn, rotation, mp, r, vel, csm_r, csm_v)
    return (lp, _lgc_initial_state(scn, lp, mp, r, vel, g, refsmmat, imu0), radar, crew_p)


def _lgc_params(scn, rotation, mp, r, vel, csm_r=None, csm_v=None):
    """LgcParams, the radar hardware and the crew's plan of the [lgc] section."""
    sec = scn.lgc
    lat, lon, az, _ = _lgc_site(scn)
    up_s, heading_s, _, _ = _site_geometry(lat, lon, az, 0.0, rotation)
    cg_height = float(np.asarray(mp.cg_m)[0])          # CG above the footpad plane (upright)
    base = LgcParams.default(enabled=1.0 if sec.enabled else 0.0, moon=rotation)
    # the LGC's altitude is that of the footpads: R*_M = site radius + CG height
    nav = replace(base.nav, site_radius_m=jnp.asarray(moon.RADIUS_M + cg_height, jnp.float64))
    f = lambda x: jnp.asarray(x, dtype=jnp.float64)  # noqa: E731
    v = scn.vehicle
    lp = replace(
        base, pdi_time_s=f(sec.pdi_time_s), site_s=f(up_s * (moon.RADIUS_M + cg_height)),
        downrange_s=f(heading_s), lr_enabled=f(1.0 if sec.landing_radar else 0.0), nav=nav,
        aps_propellant_kg=f(v.aps_propellant_kg), rcs_propellant_kg=f(v.rcs_propellant_kg),
        program=f({"descent": 0.0, "doi": 1.0, "ascent": 2.0, "rendezvous": 3.0}[sec.program]),
        guidance_law=f(1.0 if sec.guidance_law == "flown" else 0.0),
        mixing=replace(base.mixing, schedule=f(1.0 if (sec.lr_mixing or sec.guidance_law) == "flown" else 0.0)),
        doi=replace(base.doi, perilune_radius_m=f(moon.RADIUS_M + sec.doi_perilune_altitude_ft * FT),
                    ignition_time_s=f(sec.doi_ignition_time_s), throttle_initial=f(sec.doi_throttle_initial),
                    initial_duration_s=f(sec.doi_initial_duration_s), throttle_main=f(sec.doi_throttle)))
    # the ascent program's pad loads: targets, the CSM state vector (as uplinked: the CSM's own at
    # the epoch) and the target plane (the CSM's orbit plane; without a CSM, the LEM's own plane)
    h = np.cross(csm_r, csm_v) if csm_r is not None else np.cross(r, vel)
    lp = replace(lp, ascent=replace(
        lp.ascent, mode=f(1.0 if sec.ascent_mode == "intercept" else 0.0),
        ignition_time_s=f(sec.ascent_ignition_time_s if sec.program == "ascent" else np.inf),
        target_altitude_m=f(sec.ascent_target_altitude_ft * FT),
        target_radial_rate_mps=f(sec.ascent_target_radial_rate_fps * FT),
        target_horizontal_speed_mps=f(sec.ascent_target_horizontal_speed_fps * FT),
        plane_normal_m=f(h / np.linalg.norm(h)),
        intercept_time_s=f(np.inf if sec.intercept_time_s is None else sec.intercept_time_s),
        csm_position_m=f(csm_r if csm_r is not None else lp.ascent.csm_position_m),
        csm_velocity_mps=f(csm_v if csm_v is not None else lp.ascent.csm_velocity_mps),
        prelaunch=replace(lp.ascent.prelaunch, window_enabled=f(1.0 if sec.ascent_launch_window else 0.0),
                          earliest_liftoff_s=f(sec.ascent_ignition_time_s))))
    lp = set_params(lp, sec.params, "lgc.params")
    radar = replace(LandingRadarParams.default(), failed=f(0.0 if sec.landing_radar else 1.0))
    radar = set_params(radar, sec.landing_radar_params, "lgc.landing_radar_params")
    crew_p = replace(
        CrewParams.default(),
        redesignation_time_s=f(np.inf if sec.redesignation_time_s is None else sec.redesignation_time_s),
        redesignation_downrange_m=f(sec.redesignation_downrange_m),
        redesignation_crossrange_m=f(sec.redesignation_crossrange_m),
        rod_altitude_m=f(-np.inf if sec.manual_rod_below_altitude_ft is None
                         else sec.manual_rod_below_altitude_ft * FT),
        rod_sink_rate_mps=f(-sec.rod_sink_rate_fps * FT),
        face_down_until_s=f(-np.inf if sec.face_down_until_s is None else sec.face_down_until_s),
        abort_time_s=f(np.inf if sec.abort_time_s is None else sec.abort_time_s),
        abort_stage_time_s=f(np.inf if sec.abort_stage_time_s is None else sec.abort_stage_time_s),
        lr_permit_time_s=f(-np.inf if sec.lr_update_permit_time_s is None else sec.lr_update_permit_time_s))
    crew_p = set_params(crew_p, sec.crew_params, "lgc.crew_params")
    rdv_use = sec.program == "rendezvous" or (sec.ascent_mode == "intercept"
                                              and (sec.program == "ascent" or scn.mission is not None))
    if csm_r is not None and sec.rendezvous_program and rdv_use:     # program 3 (lgc/rendezvous.py)
        if scn.world.gravity != "spherical":
            raise ScenarioError('world.gravity: a rendezvous needs gravity = "spherical": the CSM flies a two-body '
                                "conic (vehicle/csm.py), and with J2 and C22 on the LEM alone the two part by "
                                "≈ 7.5 km along track per orbit from the same state")
        from lemsim.lgc import rendezvous as rdv
        rp = replace(rdv.RendezvousParams.default(),
                     intercept_time_s=f(np.inf if sec.intercept_time_s is None else sec.intercept_time_s),
                     start_time_s=f(0.0 if sec.program == "rendezvous" else np.inf))
        rp = set_params(rp, sec.rendezvous_params, "lgc.rendezvous_params")
        for field, why in rdv.pad_load_problems(rp):
            raise ScenarioError(f"lgc.rendezvous_params.{field}: {why}")
        lp = replace(lp, rendezvous=rp)
    if scn.mission is not None and sec.program == "descent":     # touchdown to lift-off (lgc/surface.py)
        from lemsim.lgc.surface import SurfaceParams
        lp = replace(lp, surface=SurfaceParams.default(stay_s=scn.mission.surface_stay_h * 3600.0))
    return lp, radar, crew_p


def _lgc_initial_state(scn, lp, mp, r, vel, g, refsmmat, imu0):
    """The initial LGC state of the [lgc] section (program 2: after its pre-launch computations)."""
    sec = scn.lgc
    f = lambda x: jnp.asarray(x, dtype=jnp.float64)  # noqa: E731
    # the state vector load: the true state plus the ground's error, radial / downrange / crossrange
    lvlh = lvlh_from_m_np(r, vel)                       # rows up, cross, along the velocity
    e = sec.state_vector_error
    pos_err = lvlh.T @ np.array([e.radial_m, e.crossrange_m, e.downrange_m])
    vel_err = lvlh.T @ np.array([e.radial_rate_mps, e.crossrange_rate_mps, e.downrange_rate_mps])
    pos_err = pos_err + lvlh[0] * sec.initial_altitude_error_m
    mass0 = float(np.asarray(mp.mass_kg)) + sec.initial_mass_error_kg
    ls = _jit(lgc_initial)(lp, f(r), f(vel), f(g), imu0.pipa.counts, f(refsmmat), f(mass0), imu0.cdu_counts,
                           f(0.0), f(pos_err), f(vel_err))
    if scn.vehicle.staged:                               # the ascent stage alone: the LGC knows it
        from lemsim.lgc.computer import _mass_estimates
        cg, inertia = _jit(_mass_estimates)(lp, f(mass0), f(1.0))
        ls = replace(ls, stage_cmd=f(1.0), cg_m=cg, inertia_kgm2=inertia)
    if lp.rendezvous is not None:                        # program 3 (lgc/rendezvous.py)
        from lemsim.lgc import rendezvous as rdv
        ls = replace(ls, rendezvous=rdv.rendezvous_initial())
    if sec.program == "ascent" and sec.ascent_launch_window:
        # the lift-off time and T_I from the window (N-PL7, N-PL8)
        ls = _jit(program2_prelaunch)(lp, ls, _jit(lgc_prelaunch)(lp))
    return ls


def _csm_attitude(scn: Scenario, csm_r, csm_v):
    """The CSM's attitude hold of ``[csm.attitude]`` (vehicle/csm.py), a point CSM without it."""
    from lemsim.vehicle.csm import ATTITUDE_LOCAL_HORIZONTAL, CsmAttitude
    a = scn.csm.attitude if scn.csm is not None else None
    if a is None:
        return CsmAttitude.point()
    body_from_lvlh = np.asarray(_jit(frames.body_dcm)(a.pitch_deg * DEG, a.yaw_deg * DEG, a.roll_deg * DEG))
    lh = a.mode == "local-horizontal"
    ref = body_from_lvlh if lh else body_from_lvlh @ lvlh_from_m_np(csm_r, csm_v)
    f = lambda x: jnp.asarray(x, dtype=jnp.float64)  # noqa: E731
    return CsmAttitude(mode=f(ATTITUDE_LOCAL_HORIZONTAL if lh else 0.0), body_from_ref=f(ref),
                       transponder_body_m=f(a.transponder_offset_m), docking_target_body_m=f(a.docking_target_offset_m))


def _ephemeris_span_s(scn: Scenario) -> float:
    """The clock span the visual ephemeris covers: the run's duration plus an hour, and a mission's
    skipped surface stay (at most its stay plus two CSM revolutions to the launch window)."""
    span = scn.run.duration_s + 3600.0
    if scn.mission is not None:
        span += scn.mission.surface_stay_h * 3600.0 + 4.0 * 3600.0
        if scn.lgc is not None and scn.lgc.program == "ascent":
            span += scn.lgc.ascent_ignition_time_s
    return span


def _ascent_refsmmat(lp, res):
    """The ascent REFSMMAT (N-PL10) of program 2's pre-launch result ``res``; with the window off,
    the same construction at the pad-loaded lift-off in the CSM plane."""
    pa = lp.ascent
    fixed = ascent_refsmmat(site_position_m(lp.site_s, lp.moon, pa.ignition_time_s), pa.plane_normal_m)
    return jnp.where(pa.prelaunch.window_enabled > 0.5, res.refsmmat, fixed)


def _absent_channels(state) -> frozenset:
    """The telemetry channels of the parts ``state`` does not have (the LGC and its landing radar,
    the rendezvous radar, program 3): they read 0, so no event may be conditioned on them."""
    from lemsim.lgc import rendezvous as rdv
    from lemsim.lgc.computer import LGC_CHANNELS
    from lemsim.sensors.rendezvous_radar import RR_CHANNELS

    out = set()
    if state.lgc is None:
        out |= {c[0] for c in LGC_CHANNELS}
    if state.sensors is None or state.sensors.rr is None:
        out |= {c[0] for c in RR_CHANNELS}
    if state.lgc is None or state.lgc.rendezvous is None:
        out |= {c[0] for c in rdv.RDV_CHANNELS}
    return frozenset(out)


def _imu_frame_outputs(p, imu, drive, cmd, dt):
    """The IMU outputs a frame carries (``imu_update`` without its state channels), at set-up."""
    return imu_update(p, imu, drive, cmd, dt, state_channels=False)[1]


@functools.lru_cache(maxsize=None)
def _jit(fn):
    """Set-up runs a few jnp functions once; jitted, they compile once and hit the disk cache
    (op-by-op eager dispatch would compile a hundred small kernels on every build); ``jitcache.jit``
    keeps their executables under a key that needs no trace (a warm build traces nothing)."""
    return jitcache.jit(fn)


def lvlh_from_m_np(r, v):
    """Local vertical / local horizontal at (r, v): X up, Z along the horizontal velocity."""
    return np.asarray(_jit(lvlh_from_m)(jnp.asarray(r), jnp.asarray(v)))


def did_you_mean(path: str, known: list[str]) -> str:
    """``"; did you mean 'a' or 'b'?"`` for the known paths nearest ``path`` (a typo in the group:
    the last name matched anywhere), or ""."""
    near = difflib.get_close_matches(path, known, n=3, cutoff=0.6)
    if not near:
        tail = path.rsplit(".", 1)[-1]
        near = [k for k in known if k.rsplit(".", 1)[-1] in
                difflib.get_close_matches(tail, [q.rsplit(".", 1)[-1] for q in known], n=3)][:3]
    return f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ""


def set_params(obj, params: dict, section: str):
    """``obj`` with each dotted ``path = value`` of a ``params`` table set (``replace_path``);
    an unknown path is refused with the nearest known paths ("did you mean")."""
    for path, value in params.items():
        try:
            obj = replace_path(obj, path, value)
        except NotAValue as exc:                   # a group, an absent part, structure
            raise ScenarioError(f"{section}.{path}: {exc.args[0]}") from None
        except KeyError:
            known = leaf_paths(obj)
            leaf = next((k for k in known if path.startswith(k + ".")), None)
            if leaf is not None:
                raise ScenarioError(f"{section}.{path}: {leaf!r} is a parameter value, not a group; "
                                    f"set {section}.{leaf!r} itself") from None
            raise ScenarioError(f"{section}.{path}: no such parameter{did_you_mean(path, known)} "
                                f"(docs/parameters.md lists every path)") from None
        except (ValueError, TypeError) as exc:
            raise ScenarioError(f"{section}.{path}: {exc}") from None
    return obj


def _imu_params(section: ImuSection) -> ImuParams:
    return set_params(ImuParams.default(), section.params, "imu.params")




def _require_finite(field: str, **arrays) -> None:
    bad = [k for k, a in arrays.items() if not np.all(np.isfinite(np.asarray(a, dtype=float)))]
    if bad:
        raise ScenarioError(f"{field}: gives a non-finite initial {', '.join(bad)} (check the values: "
                            "a velocity along the radius has no local horizontal for the attitude)")


def _gravity_params(w: WorldSection, mu: float) -> GravityParams:
    g = low_degree_gravity(mu) if w.gravity == "j2c22" else spherical_gravity(mu)
    if w.j2 is not None:
        g = replace(g, j2=jnp.asarray(w.j2, jnp.float64))
    if w.c22 is not None:
        g = replace(g, c22=jnp.asarray(w.c22, jnp.float64))
    return g


def _site_latlon_deg(scn: Scenario):
    """The landing site of the scenario (LGC, descent orbit or landed), or None."""
    if scn.lgc is not None or scn.initial.descent_orbit is not None:
        lat, lon, _, _ = _lgc_site(scn)
        if lat is not None and lon is not None:
            return lat, lon
    if scn.initial.landed is not None:
        return scn.initial.landed.latitude_deg, scn.initial.landed.longitude_deg
    return None


def _terrain_params(scn: Scenario):
    """The [world.terrain] choice built into the one height grid (lemsim.world.terrain)."""
    t = scn.world.terrain
    if t.kind == "sphere":
        return terrain.flat_terrain(moon.RADIUS_M)
    if t.kind == "profile":
        path = Path(t.profile_csv)
        if not path.is_file():
            shipped = terrain.example_profile_path().parent / t.profile_csv
            if not shipped.is_file():
                raise ScenarioError(f"world.terrain.profile_csv: file {t.profile_csv!r} does not exist (nor is it "
                                    f"a shipped profile: {terrain.EXAMPLE_PROFILE})")
            path = Path(str(shipped))
        try:
            d, h = terrain.read_profile_csv(path)
            return terrain.great_circle_profile_terrain(
                d, h, t.start_latitude_deg * DEG, t.start_longitude_deg * DEG, t.azimuth_deg * DEG,
                t.half_width_m, 100.0 if t.spacing_m is None else t.spacing_m, moon.RADIUS_M)
        except (OSError, ValueError) as exc:
            field = "spacing_m" if "spacing_m" in str(exc) else "profile_csv"
            raise ScenarioError(f"world.terrain.{field}: {exc}") from None
    lat, lon = t.center_latitude_deg, t.center_longitude_deg
    if lat is None or lon is None:
        site = _site_latlon_deg(scn)
        if site is None:
            raise ScenarioError("world.terrain.center_latitude_deg / center_longitude_deg: give the crater "
                                "field's centre (the scenario has no landing site to default to)")
        lat = site[0] if lat is None else lat
        lon = site[1] if lon is None else lon
    if abs(lat) > 85.0:
        raise ScenarioError(f"world.terrain.center_latitude_deg: the crater field must lie within ±85° (got {lat})")
    try:
        grid, _ = terrain.crater_field_terrain(
            t.seed, lat * DEG, lon * DEG, t.half_size_m, t.density_per_km2, t.diameter_min_m, t.diameter_max_m,
            t.cumulative_index, t.depth_to_diameter, t.rim_to_diameter,
            20.0 if t.spacing_m is None else t.spacing_m, moon.RADIUS_M)
    except ValueError as exc:
        # the field's extent (centre ± half_size_m) past ±85°, or too many grid points for spacing_m
        field = "half_size_m" if "latitude" in str(exc) else "spacing_m"
        raise ScenarioError(f"world.terrain.{field}: {exc}") from None
    return grid


def build(scn: Scenario) -> Built:
    """SimParams, initial SimState and RunConfig for a validated scenario.

    Any error raised while building is a ``ScenarioError`` naming the section being set up
    (``_build`` notes each section in ``where`` as it starts on it)."""
    where = ["scenario"]
    try:
        return _build(scn, where)
    except ScenarioError:
        raise
    except Exception as exc:  # noqa: BLE001 - reported with the section's name
        raise ScenarioError(f"{where[-1]}: cannot be set up ({type(exc).__name__}: {exc})") from None


def _build(scn: Scenario, where: list[str]) -> Built:
    where.append("epoch_utc")
    epoch = Epoch.from_utc_iso(scn.epoch_utc)
    rotation = moon.moon_rotation(epoch)
    s_from_m0 = np.asarray(rotation.s_from_m0)
    w_m = np.asarray(moon_omega_m(rotation))
    where.append("vehicle")
    f = lambda x: jnp.asarray(x, dtype=jnp.float64)
    mu = moon.MU_M3PS2

    v = scn.vehicle
    mass_p = MassParams.default()
    if v.descent_dry_kg is not None:
        mass_p = replace(mass_p, descent_dry_kg=f(v.descent_dry_kg))
    if v.ascent_dry_kg is not None:
        mass_p = replace(mass_p, ascent_dry_kg=f(v.ascent_dry_kg))
    staged = 1.0 if v.staged else 0.0

    burns = scn.burns
    sequencer_p = seq.SequencerParams(
        start_s=f([b.start_s for b in burns]),
        max_duration_s=f([b.duration_s for b in burns]),
        throttle=f([b.throttle for b in burns]),
        engine=f([seq.ENGINE_CODES[b.engine] for b in burns]),
        cutoff_dv_mps=f([b.cutoff_delta_v_mps if b.cutoff_delta_v_mps is not None else np.inf
                         for b in burns]),
        staging_s=f(np.inf if v.stage_at_s is None else v.stage_at_s),
    )
    params = SimParams(
        dt_s=f(1.0 / scn.run.base_rate_hz),
        gravity=_gravity_params(scn.world, mu),
        terrain=_terrain_params(scn),
        moon=rotation,
        mass=mass_p,
        propulsion=PropulsionParams.default(),
        sequencer=sequencer_p,
        dps_trim_enabled=f(1.0 if v.dps_trim else 0.0),
        imu=_imu_params(scn.imu),
    )

    mp = _jit(mass_properties)(mass_p, v.dps_propellant_kg, v.aps_propellant_kg, v.rcs_propellant_kg, staged)
    cg = np.asarray(mp.cg_m)
    ini = scn.initial
    att = ini.attitude
    landed = 0.0
    touchdown = new_touchdown()
    where.append("initial")
    if ini.landed is not None:
        lat, lon = ini.landed.latitude_deg * DEG, ini.landed.longitude_deg * DEG
        up_s = np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)])
        east_s = np.array([-math.sin(lon), math.cos(lon), 0.0])
        north_s = np.cross(up_s, east_s)
        hd = ini.landed.heading_deg * DEG
        z_s = math.cos(hd) * north_s + math.sin(hd) * east_s
        body_from_s = np.stack([up_s, np.cross(z_s, up_s), z_s])
        pos_s = up_s * moon.RADIUS_M + body_from_s.T @ cg
        r = s_from_m0.T @ pos_s
        vel = np.cross(w_m, r)
        g = body_from_s @ s_from_m0
        omega = g @ w_m
        landed = 1.0
        touchdown = Touchdown(time_s=f(0.0), vertical_speed_mps=f(0.0), horizontal_speed_mps=f(0.0),
                              tilt_rad=f(0.0), position_s_m=f(pos_s), body_from_s=f(body_from_s))
    else:
        if ini.near_csm is not None:
            c_r, c_v = (_csm_site_pass_state(scn, rotation, mu) if scn.csm.site_pass is not None
                        else _orbit_state(scn.csm.orbit, s_from_m0, mu))
            lv = lvlh_from_m_np(c_r, c_v)
            d_r = lv.T @ np.asarray(ini.near_csm.position_lvlh_m)
            omega = np.cross(c_r, c_v) / (c_r @ c_r)          # the LVLH frame's rate (M axes)
            r = c_r + d_r
            vel = c_v + lv.T @ np.asarray(ini.near_csm.velocity_lvlh_mps) + np.cross(omega, d_r)
        elif ini.intercept_burnout is not None:
            c_r, c_v = (_csm_site_pass_state(scn, rotation, mu) if scn.csm.site_pass is not None
                        else _orbit_state(scn.csm.orbit, s_from_m0, mu))
            r, vel = _intercept_burnout_state(ini.intercept_burnout, c_r, c_v, scn.lgc.intercept_time_s, mu)
        elif ini.orbit is not None:
            r, vel = _orbit_state(ini.orbit, s_from_m0, mu)
        elif ini.descent_orbit is not None:
            r, vel = _descent_orbit_state(ini.descent_orbit, rotation, mu)
        else:
            r, vel = np.asarray(ini.state.position_m), np.asarray(ini.state.velocity_mps)
        lvlh = lvlh_from_m_np(r, vel)
        g = np.asarray(_jit(frames.body_dcm)(att.pitch_deg * DEG, att.yaw_deg * DEG, att.roll_deg * DEG)) @ lvlh
        omega = np.asarray(att.rates_degps) * DEG
    _require_finite("initial", position=r, velocity=vel, attitude=g, rates=omega)
    where.append("csm.orbit")
    if scn.csm is not None and scn.csm.site_pass is not None:
        csm_r, csm_v = _csm_site_pass_state(scn, rotation, mu)
    elif scn.csm is not None:
        csm_r, csm_v = _orbit_state(scn.csm.orbit, s_from_m0, mu)
    else:
        csm_r, csm_v = np.array([moon.RADIUS_M + 111_000.0, 0.0, 0.0]), np.array([0.0, 1633.0, 0.0])

    lem = RigidState(position_m=f(r), velocity_mps=f(vel), attitude_q=_jit(frames.dcm_to_quat)(f(g)),
                     omega_body_radps=f(omega), dps_propellant_kg=f(v.dps_propellant_kg),
                     aps_propellant_kg=f(v.aps_propellant_kg), rcs_propellant_kg=f(v.rcs_propellant_kg))
    state = SimState(
        frame=jnp.asarray(0, dtype=jnp.int64),
        lem=lem,
        dps_on=f(0.0), dps_throttle=f(0.0), dps_throttle_command=f(0.0),
        dps_gimbal_rad=jnp.clip(_jit(dps_trim_command)(params.propulsion, mp.cg_m),
                                -params.propulsion.dps_gimbal_limit_rad,
                                params.propulsion.dps_gimbal_limit_rad) * params.dps_trim_enabled,
        aps_on=f(0.0), aps_thrust=f(0.0),
        rcs_on_time_left_s=jnp.zeros(16), rcs_duty=jnp.zeros(16),
        staged=f(staged), landed=f(landed), touchdown=touchdown,
        delta_v_mps=f(0.0),
        sequencer=seq.initial_state(sequencer_p),
        csm=replace(csm_from_state(f(csm_r), f(csm_v)), attitude=_csm_attitude(scn, csm_r, csm_v)),
        refsmmat=jnp.eye(3), imu=None, imu_out={}, lgc=None, sensors=None, crew=None,
        key=prng_key(scn.run.seed),
    )
    where.append("imu")
    if scn.imu.refsmmat == "landing-site":
        refsmmat = landing_site_refsmmat(*_lgc_site(scn), rotation)
    elif scn.imu.refsmmat == "ascent":
        # the LGC's own pre-launch (its pad loads): the ascent REFSMMAT at the planned lift-off
        lp_pre, _, _ = _lgc_params(scn, rotation, mp, r, vel, csm_r, csm_v)
        refsmmat = np.asarray(_jit(_ascent_refsmmat)(lp_pre, _jit(lgc_prelaunch)(lp_pre)))
    else:
        refsmmat = {"lvlh": lvlh_from_m_np(r, vel), "m-frame": np.eye(3), "body": g}[scn.imu.refsmmat]
    if ini.landed is not None:
        sf_m = np.cross(w_m, np.cross(w_m, r)) - np.asarray(_jit(gravity_m_at)(params.gravity, f(r), rotation, f(0.0)))
    else:
        sf_m = np.zeros(3)
    drive = ImuDrive(body_from_m=f(g), desired_from_m=f(refsmmat), omega_body_radps=f(omega),
                     omega_dot_body_radps2=jnp.zeros(3), specific_force_body_mps2=f(g @ sf_m),
                     time_s=f(0.0), cg_position_body_m=mp.cg_m)
    mis = _jit(euler_dcm)(f(np.asarray(scn.imu.initial_misalignment_arcsec) * ARCSEC))
    imu0 = _jit(imu_initial_state)(params.imu, replace(drive, desired_from_m=mis @ f(refsmmat)),
                                      key=prng_key(scn.run.seed + 1))
    imu0 = replace(imu0, platform_from_desired=mis)
    # the outputs at the epoch: one vanishing frame (1 µs) from the initial state
    imu_out0 = _jit(_imu_frame_outputs)(params.imu, imu0, drive, ImuCommands.default(), f(1e-6))
    state = replace(state, refsmmat=f(refsmmat), imu=imu0, imu_out=imu_out0)
    where.append("lgc")
    if scn.lgc is not None:
        from lemsim.lgc.autopilot import DAP_CYCLE_S

        dap_frames = scn.run.base_rate_hz * DAP_CYCLE_S
        if abs(dap_frames - round(dap_frames)) > 1e-9 or round(dap_frames) < 1:
            raise ScenarioError(f"run.base_rate_hz: with the LGC the frame rate must be a whole multiple of the "
                                f"DAP's 10 Hz (got {scn.run.base_rate_hz:g} Hz: the DAP would run off its 0.1-s cycle)")
        lgc_p, lgc_s, radar_p, crew_p = _lgc_build(scn, rotation, mp, r, vel, g, refsmmat, imu0,
                                                   csm_r if scn.csm is not None else None, csm_v)
        params = replace(params, lgc=lgc_p, landing_radar=radar_p, crew=crew_p)
        rr_on = lgc_p.rendezvous is not None
        if rr_on:
            from lemsim.sensors.rendezvous_radar import RrParams
            params = replace(params, rendezvous_radar=set_params(RrParams.default(), scn.lgc.rendezvous_radar_params,
                                                                 "lgc.rendezvous_radar_params"))
        state = replace(state, lgc=lgc_s, sensors=sensor_initial(rr_on), crew=crew_initial(crew_p))
    if scn.mission is not None:                          # the surface stay's time skip (sim/mission.py)
        from lemsim.sim.mission import MissionParams, MissionState
        ms = scn.mission
        params = replace(params, mission=replace(
            MissionParams.default(), skip_enabled=f(1.0 if ms.skip_stay else 0.0), lead_s=f(ms.lead_s),
            realign_to_ascent=f(1.0 if ms.realign_to_ascent else 0.0),
            realign_misalignment_rad=f(np.asarray(ms.realign_misalignment_arcsec) * ARCSEC)))
        state = replace(state, mission=MissionState.initial(state.refsmmat))
    vis = VisualParams.default(ephemeris_table(epoch, _ephemeris_span_s(scn)))
    if scn.csm is not None and scn.csm.attitude is not None:
        # sheet J's CSM model (J-62) shows the CSM's own attitude hold (vehicle/csm.py)
        att = state.csm.attitude
        vis = replace(vis, csm_attitude_mode=att.mode,
                      csm_attitude_rad=_jit(frames.csm_attitude_angles)(att.body_from_ref))
    for path, value in scn.visual.params.items():
        try:
            vis = replace_path(vis, path, value)
        except (KeyError, ValueError) as exc:
            raise ScenarioError(f"visual.params.{path}: {exc.args[0]}") from None
    params = replace(params, visual=vis)
    where.append("events")
    table, switches = build_table(scn.events, scn.crew.timeline, params, _absent_channels(state))
    if table is not None:
        params = replace(params, events=table)
        state = replace(state, switches=switches)
    fpr = int(round(scn.run.base_rate_hz / scn.run.record_rate_hz))
    config = RunConfig(frames_per_record=fpr, records_per_chunk=scn.run.chunk_records,
                       duration_s=scn.run.duration_s, stop_on_touchdown=scn.run.stop_on_touchdown,
                       stop_on_propellant_out=scn.run.stop_on_propellant_out)
    where.append("dispersions")
    check_dispersions(scn.dispersions, params, state)        # paths and sizes against the built tree
    # strongly typed leaves, like the chunk's outputs: the second chunk call must not recompile
    return Built(scenario=scn, epoch=epoch, params=strong_types(params), state=strong_types(state), config=config)
