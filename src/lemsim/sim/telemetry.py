"""The telemetry registry: the one place that declares every channel.

A channel is a dotted name ``group.name_unit`` (``true.altitude_m``); its group names the
subsystem that produces it. ``docs/telemetry.md`` is generated from this registry
(``python -m lemsim.sim.telemetry > docs/telemetry.md``) and a test keeps the two equal.

Subsystems declare their channels in their own modules as lists of ``Channel`` and this module
gathers them; ``sim.step.telemetry`` must produce exactly these names (tested).
"""

from __future__ import annotations

import dataclasses
import sys


@dataclasses.dataclass(frozen=True)
class Channel:
    name: str
    unit: str
    frame: str
    description: str

    @property
    def subsystem(self) -> str:
        return self.name.split(".", 1)[0] if "." in self.name else "sim"


#: One spelling per unit: the unit column as written (``m/s``) and the suffix that names carry
#: (``_mps``). A test keeps every channel's name and unit consistent with this table.
UNIT_SUFFIX = {"m": "m", "m/s": "mps", "m/s^2": "mps2", "deg": "deg", "deg/s": "degps", "rad": "rad",
               "rad/s": "radps", "s": "s", "kg": "kg", "N": "n", "arcsec": "arcsec", "meru": "meru",
               "degF": "degf", "V rms": "vrms", "count": "counts", "1": ""}


def _vec(prefix: str, unit: str, frame: str, what: str, axes: str = "xyz") -> list[Channel]:
    suffix = f"_{UNIT_SUFFIX[unit]}" if UNIT_SUFFIX[unit] else ""
    return [Channel(f"{prefix}_{a}{suffix}", unit, frame, f"{what}, {a.upper()} component")
            for a in axes]


CORE_CHANNELS: list[Channel] = [
    Channel("time_s", "s", "-", "Simulated time since the scenario epoch (end of the frame)."),
    Channel("frame", "1", "-", "Base-frame counter."),
    Channel("true.altitude_m", "m", "S",
            "Height of the vehicle origin (footpad plane) above the local terrain."),
    Channel("true.altitude_rate_mps", "m/s", "S",
            "Rate of change of the altitude (radial surface-relative velocity)."),
    Channel("true.inertial_speed_mps", "m/s", "M", "Speed of the CG in the M-frame."),
    Channel("true.horizontal_speed_mps", "m/s", "S",
            "Surface-relative horizontal speed (the Moon's rotation removed)."),
    Channel("true.latitude_deg", "deg", "S", "Selenographic latitude of the CG."),
    Channel("true.longitude_deg", "deg", "S", "Selenographic longitude of the CG (east positive)."),
    *_vec("true.position", "m", "M", "CG position"),
    *_vec("true.velocity", "m/s", "M", "CG inertial velocity"),
    *_vec("true.attitude_q", "1", "B from M", "Attitude quaternion (scalar first)", axes="wxyz"),
    Channel("true.pitch_deg", "deg", "LVLH",
            "Body attitude relative to local vertical / local horizontal: pitch (about Y, first)."),
    Channel("true.yaw_deg", "deg", "LVLH", "Body attitude relative to LVLH: yaw (about Z, second)."),
    Channel("true.roll_deg", "deg", "LVLH", "Body attitude relative to LVLH: roll (about X, third)."),
    *_vec("true.body_rate", "deg/s", "B", "Body angular rate p, q, r"),
    Channel("true.tilt_deg", "deg", "S", "Angle between the body +X axis and the local vertical."),
    Channel("true.mass_kg", "kg", "-", "Total vehicle mass."),
    *_vec("true.cg", "m", "B", "Centre of gravity from the footpad-plane origin"),
    Channel("true.delta_v_mps", "m/s", "-",
            "Accumulated non-gravitational velocity change |F/m| dt since the start."),
    Channel("true.landed", "1", "-", "1 once the footpads are on the surface."),
    Channel("dps.throttle", "1", "-", "Actual DPS thrust as a fraction of the rated 10,500 lbf."),
    Channel("dps.throttle_command", "1", "-", "Commanded DPS throttle fraction (after limits)."),
    Channel("dps.thrust_n", "N", "-", "DPS thrust."),
    Channel("dps.gimbal_pitch_deg", "deg", "B", "DPS trim gimbal angle about body Y."),
    Channel("dps.gimbal_roll_deg", "deg", "B", "DPS trim gimbal angle about body Z."),
    Channel("dps.propellant_kg", "kg", "-", "DPS propellant remaining."),
    Channel("aps.on", "1", "-", "1 while the ascent engine fires."),
    Channel("aps.thrust_n", "N", "B", "APS thrust (first-order build-up and tail-off after the on/off command)."),
    Channel("aps.propellant_kg", "kg", "-", "APS propellant remaining."),
    Channel("rcs.propellant_kg", "kg", "-", "RCS propellant remaining (systems A and B)."),
    Channel("rcs.jets_firing", "1", "-", "Number of RCS jets firing at the end of the frame."),
    Channel("seq.active_burn", "1", "-", "Index of the scheduled burn in progress (−1: none)."),
    *_vec("csm.position", "m", "M", "CSM position (two-body, Kepler)"),
    *_vec("csm.velocity", "m/s", "M", "CSM velocity"),
    Channel("csm.range_m", "m", "M", "Distance LEM CG to CSM."),
    Channel("sim.events_fired", "1", "-", "Number of the scenario's events that have fired so far."),
]


def all_channels() -> list[Channel]:
    """Every telemetry channel lemsim can produce, in recording order."""
    from lemsim.displays.visual import VIS_CHANNELS
    from lemsim.lgc.computer import LGC_CHANNELS
    from lemsim.lgc.rendezvous import RDV_CHANNELS
    from lemsim.pgns.imu import IMU_CHANNELS
    from lemsim.sensors.rendezvous_radar import RR_CHANNELS
    from lemsim.sim.mission import MISSION_CHANNELS
    from lemsim.vehicle.csm import CSM_ATTITUDE_CHANNELS

    chans = list(CORE_CHANNELS) + [Channel(*c) for c in IMU_CHANNELS] + [Channel(*c) for c in LGC_CHANNELS]
    chans += [Channel(*c) for c in RR_CHANNELS] + [Channel(*c) for c in RDV_CHANNELS]
    chans += [Channel(*c) for c in VIS_CHANNELS]
    chans += [Channel(*c) for c in CSM_ATTITUDE_CHANNELS] + [Channel(*c) for c in MISSION_CHANNELS]
    names = [c.name for c in chans]
    if len(set(names)) != len(names):
        raise RuntimeError("duplicate telemetry channel names")
    return chans


def channel_map() -> dict[str, Channel]:
    return {c.name: c for c in all_channels()}


def markdown() -> str:
    """The text of docs/telemetry.md."""
    lines = [
        "# Telemetry channels",
        "",
        "Generated from `lemsim.sim.telemetry` by `make docs`; do not edit by hand.",
        "Names are `group.name_unit`; the group is the subsystem that produces the channel.",
        "Frames: M (Moon-centred inertial, mean equator and equinox of date), S (selenographic),",
        "B (LEM body), LVLH (local vertical, local horizontal: X up, Z along the horizontal",
        "velocity, Y = Z × X), P (the IMU's platform, the stable member), G (the LGC's guidance",
        "frame of sheet M), LR antenna (the landing radar's antenna axes), CSM B (the CSM's body).",
        "Relations: `A from C` is the attitude of frame A relative to C (B from M: the body's",
        "quaternion from M; P from R: the platform's misalignment from the REFSMMAT's desired",
        "frame; P from P_ref: its drift since the last re-initialisation), and P->B the gimbal",
        "angles that turn the platform into the body (L-10). Sheet J (`vis.`): W_l, W_r, W_a window",
        "axes, T_q telescope detent, film (film strip), T (terrain: X_T up), table (rendezvous table",
        "ρ₁ρ₂ρ₃), view (the view shown).",
        "",
        "| channel | unit | frame | description |",
        "|---|---|---|---|",
    ]
    for c in all_channels():
        lines.append(f"| `{c.name}` | {c.unit} | {c.frame} | {c.description} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(markdown())
