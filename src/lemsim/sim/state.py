"""The executive's pytrees: ``SimParams``, ``SimState`` and ``Inputs``.

* ``SimParams`` — everything constant during a run that a dispersion or an instructor may
  change: vehicle constants, error coefficients, schedules, and every malfunction switch as an
  array leaf. Replacing a field never recompiles; only ``dt_s``-independent shapes and the
  static ``frames_per_record`` do.
* ``SimState`` — the true motion, actuator states, subsystem states and the PRNG key.
* ``Inputs`` — what the crew or instructor does in a frame (manual throttle, jets, staging).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from lemsim.displays.visual import VisualParams
from lemsim.lgc.computer import LgcParams, LgcState
from lemsim.sensors.landing_radar import LandingRadarParams
from lemsim.sensors.rendezvous_radar import RrParams
from lemsim.sim.crew import CrewParams, CrewState
from lemsim.sim.events import EventTable, SwitchState
from lemsim.sim.mission import MissionParams, MissionState
from lemsim.sim.sensors import SensorState
from lemsim.pgns.imu import ImuCommands, ImuParams, ImuState
from lemsim.pytree import pytree_dataclass
from lemsim.sim.sequencer import SequencerParams, SequencerState
from lemsim.vehicle.dynamics import RigidState
from lemsim.vehicle.mass import MassParams
from lemsim.vehicle.propulsion import PropulsionParams
from lemsim.vehicle.csm import CsmState
from lemsim.world.gravity import GravityParams
from lemsim.world.moon import MoonRotation
from lemsim.world.terrain import TerrainParams

Array = jnp.ndarray


@pytree_dataclass
class SimParams:
    dt_s: Array                       # base frame (s); RK4 step of the true motion
    gravity: GravityParams            # truth gravity: μ, and the J2/C22 field with its switch
    terrain: TerrainParams            # reference sphere R_M and the height grid (flat by default)
    moon: MoonRotation               # S-frame from M-frame during the run
    mass: MassParams
    propulsion: PropulsionParams
    sequencer: SequencerParams
    dps_trim_enabled: Array           # 1: the gimbal drive trims thrust through the CG
    imu: ImuParams                    # sheet L: IMU, PSA, CDU coefficients and malfunction switches
    lgc: LgcParams | None = None      # the LGC program (None: no [lgc] section, no LGC traced)
    landing_radar: LandingRadarParams | None = None  # the radar hardware (with the LGC)
    crew: CrewParams | None = None    # the scripted crew's plan (with the LGC)
    visual: VisualParams | None = None  # sheet J drives (telemetry only; None: vis. channels read 0)
    events: EventTable | None = None  # the scenario's events and the slots they drive (sim/events.py)
    rendezvous_radar: RrParams | None = None  # the RR hardware (with the LGC's program 3)
    mission: MissionParams | None = None  # a whole mission's surface-stay time skip (sim/mission.py)

    @property
    def mu_m3ps2(self) -> Array:
        """The lunar μ (of the truth's point mass, the CSM's conic and the set-up conics)."""
        return self.gravity.mu_m3ps2


@pytree_dataclass
class Touchdown:
    """What the surface contact recorded (frozen once ``landed``)."""

    time_s: Array
    vertical_speed_mps: Array       # downward speed relative to the surface at contact
    horizontal_speed_mps: Array
    tilt_rad: Array
    position_s_m: Array             # CG position in S axes while landed
    body_from_s: Array              # attitude relative to the surface while landed


@pytree_dataclass
class SimState:
    frame: Array                    # int64 base-frame counter
    lem: RigidState
    dps_on: Array                   # 1 while the DPS is commanded on
    dps_throttle: Array             # actual throttle (lagged)
    dps_throttle_command: Array
    dps_gimbal_rad: Array           # (2,)
    aps_on: Array
    aps_thrust: Array               # actual APS thrust, fraction of rated (build-up and tail-off)
    rcs_on_time_left_s: Array       # (16,)
    rcs_duty: Array                 # (16,) last frame's duty
    staged: Array
    landed: Array
    touchdown: Touchdown
    delta_v_mps: Array              # accumulated |F/m| dt
    sequencer: SequencerState
    csm: CsmState                   # two-body CSM, propagated from its epoch state (Kepler)
    refsmmat: Array                 # c_ij, desired platform from M (LGC memory, D-20/D-30)
    imu: ImuState                   # sheet L hardware state
    imu_out: dict                   # the IMU/PSA/CDU outputs of the last frame (imu_update, state_channels=False)
    lgc: LgcState | None            # LGC memory (None without an [lgc] section)
    sensors: SensorState | None     # the sensor stage's last readings (with the LGC)
    crew: CrewState | None          # the scripted crew's memory (with the LGC)
    key: Array                      # PRNG key (noise draws fold in the frame counter)
    switches: SwitchState | None = None  # slot values in force and the event cursor (with events)
    mission: MissionState | None = None  # the time skip's clock offset (with SimParams.mission)


@pytree_dataclass
class Inputs:
    """Crew and instructor actions for one frame (``manual`` = 1 overrides the sequencer)."""

    manual: Array
    dps_on: Array
    dps_throttle: Array
    aps_on: Array
    rcs_request_s: Array            # (16,) new pulse requests (0: none)
    stage: Array
    imu: ImuCommands                # IMU switches and align commands (cage, power, B335, B399)

    @classmethod
    def none(cls) -> "Inputs":
        z = jnp.zeros(())
        return cls(manual=z, dps_on=z, dps_throttle=z, aps_on=z, rcs_request_s=jnp.zeros(16), stage=z,
                   imu=ImuCommands.default())


def time_s(p: SimParams, s: SimState):
    """Simulated time at the start of the frame ``s.frame`` (plus the surface stay skipped, in a
    mission run: ``sim/mission.py``)."""
    t = s.frame.astype(jnp.float64) * p.dt_s
    return t if s.mission is None else t + s.mission.time_offset_s


def new_touchdown() -> Touchdown:
    z = jnp.zeros(())
    return Touchdown(time_s=jnp.asarray(jnp.nan), vertical_speed_mps=z, horizontal_speed_mps=z,
                     tilt_rad=z, position_s_m=jnp.zeros(3), body_from_s=jnp.eye(3))


def prng_key(seed: int) -> Array:
    return jax.random.key_data(jax.random.key(seed))
