"""The malfunction catalogue: every failure and mode switch an instructor can insert, in one registry.

Each :class:`Malfunction` is a named set of ``{path: failed value}`` on :class:`SimParams`, with
its effect in a sentence, the seed's boolean where there is one, and the values allowed. Paths
are spelled from the ``SimParams`` root as :func:`lemsim.pytree.replace_path` spells them, an
element of an array leaf as ``path[i]`` (``"propulsion.rcs_jet_enabled[3]"``);
:func:`set_path` / :func:`get_path` resolve that spelling. Every leaf named here is read from
the params by the step in every frame (none is copied into the state at build time), so an
event (``sim/events.py``) or the station can insert or remove a malfunction mid-run by setting
the leaf, without a recompile. Removing a malfunction restores the scenario's nominal values
but for the leaves another inserted malfunction also sets (:func:`removed_values` at the
station; a scenario event's restore row, ``sim/events.py``, finds the same in the loop).

Rendezvous-radar entries (``rendezvous_radar.*``) apply where ``SimParams`` carries the radar:
the scenarios with the LGC's program 3 (a [csm] and the rendezvous program, lgc/rendezvous.py).

``python -m lemsim.sim.malfunctions > docs/malfunctions.md`` writes the catalogue document;
``lemsim malfunctions`` lists the entries.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from typing import Any

import jax.numpy as jnp
import numpy as np

from lemsim.pytree import replace_path
from lemsim.sim import events as ev

DEG = math.pi / 180.0


# --- path spelling (the events' slot spelling, sim/events.py) ---------------------------------

def split_path(path: str) -> tuple[str, int | None]:
    """``"a.b[3]"`` → ``("a.b", 3)``; ``"a.b"`` → ``("a.b", None)`` (``events.parse_slot``)."""
    return ev.parse_slot(path)


def get_path(obj: Any, path: str):
    """The value at ``path`` (a leaf, or one element of it with ``[i]``)."""
    leaf, idx = split_path(path)
    v = ev.get_path(obj, leaf)
    if dataclasses.is_dataclass(v):
        raise KeyError(f"path {path!r} names a group, not a leaf")
    if idx is None:
        return v
    arr = jnp.asarray(v)
    if arr.ndim != 1 or not 0 <= idx < arr.shape[0]:
        raise KeyError(f"path {path!r}: index {idx} outside the leaf of shape {arr.shape}")
    return arr[idx]


def set_path(obj: Any, path: str, value: Any):
    """``obj`` with the value at ``path`` replaced (shape kept, float64: no recompile)."""
    leaf, idx = split_path(path)
    if idx is None:
        return replace_path(obj, leaf, value)
    get_path(obj, path)                                  # validates the index
    old = jnp.asarray(ev.get_path(obj, leaf), jnp.float64)
    return replace_path(obj, leaf, old.at[idx].set(jnp.asarray(value, jnp.float64)))


# --- the registry -----------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Malfunction:
    name: str
    """Stable kebab-case name."""
    effect: str
    """What it does, one sentence."""
    seed_id: str
    """The seed's boolean or equation (empty where the seed has none)."""
    sets: dict
    """``{path: failed value}`` (paths from the SimParams root)."""
    allowed: str
    """The values allowed for the leaves (the failed value is the preset)."""
    group: str


def _m(group, name, effect, seed_id, sets, allowed):
    return Malfunction(name=name, effect=effect, seed_id=seed_id, sets=dict(sets), allowed=allowed, group=group)


_BOOL_FAIL0 = "0 (failed) or 1 (normal)"
_BOOL_FAIL1 = "1 (failed) or 0 (normal)"
_AXES = "xyz"
_GIMBALS = (("inner", 0, "B52", "b52_ig_cdu_fail"), ("middle", 1, "B51", "b51_mg_cdu_fail"),
            ("outer", 2, "B53", "b53_og_cdu_fail"))
_JET_KIND = ("+X (up-firing)", "-X (down-firing)", "side (Y)", "side (Z)")
_QUADS = ("I", "II", "III", "IV")


def _catalogue() -> list[Malfunction]:
    out: list[Malfunction] = []
    g = "PSA power supplies and the FIM (sheet L, PSA)"
    out += [
        _m(g, "imu-3k2-timing-loss", "The 3.2 kpps timing of the 3.2 kc supply is lost: B320 drops, so gyro torquing, "
           "fine align and the PIPAs stop, the reference-loss disturbing function acts and the FIM sets B330.",
           "B300", {"imu.psa.b300_3k2_pps_timing": 0.0}, _BOOL_FAIL0),
        _m(g, "imu-3k2-feedback-loss", "The 3.2 kc feedback to its supply is lost: B320 drops (as for the timing loss).",
           "B301", {"imu.psa.b301_3k2_feedback": 0.0}, _BOOL_FAIL0),
        _m(g, "imu-minus28vdc-loss", "The 25.6 kpps sync of the -28 VDC is lost: B322 drops, the coarse-align slew "
           "stops and the amplifier-loss disturbing function acts (reconstructed gate).",
           "B302 (B322)", {"imu.psa.b302_25k6_pps_sync": 0.0}, _BOOL_FAIL0),
        _m(g, "imu-800cps-loss", "The 800 pps to the 800 cps supply is lost: B321, B325 and B326 drop, so the spin "
           "supply and coarse align are lost, the IMU cools at 0.005 F/s and the FIM sets B330.",
           "B303 (B321)", {"imu.psa.b303_800_pps": 0.0}, _BOOL_FAIL0),
        _m(g, "imu-operate-power-fail", "IMU operate power is lost (B584): every supply drops, the disturbing "
           "functions drive the platform; when it returns the IMU cages for the turn-on time.",
           "B323 (B584)", {"imu.psa.operate_power_available": 0.0}, _BOOL_FAIL0),
        _m(g, "imu-standby-power-fail", "IMU standby power is lost (B581): B324 drops and the temperature "
           "controller's recovery toward nominal stops (reconstructed gate).",
           "B324 (B581)", {"imu.psa.standby_power_available": 0.0}, _BOOL_FAIL0),
        _m(g, "imu-spin-phase0-loss", "The 0 deg phase of the two-phase spin supply is lost alone: B325 drops, the "
           "FIM sets B330 and the spin-loss disturbing function acts; 800 cps (B321) stays.",
           "B325", {"imu.psa.spin_phase0_available": 0.0}, _BOOL_FAIL0),
        _m(g, "imu-spin-phase90-loss", "The 90 deg phase of the two-phase spin supply is lost alone: B326 drops, the "
           "FIM sets B330 and the spin-loss disturbing function acts; 800 cps (B321) stays.",
           "B326", {"imu.psa.spin_phase90_available": 0.0}, _BOOL_FAIL0),
    ]
    for axis, i, b in (("inner", 0, "B328"), ("middle", 1, "B329"), ("outer", 2, "B327")):
        out.append(_m(g, f"imu-{axis}-servo-error", f"The {axis}-gimbal servo error reads 6 V rms above its rate "
                      f"term: {b} and the FIM's B330 are set.", b, {f"imu.psa.servo_error_bias_vrms[{i}]": 6.0},
                      "V rms >= 0 (>= 5.5 trips the FIM)"))
    g = "IMU modes"
    out += [
        _m(g, "imu-cage", "The IMU is caged whatever the CAGE switch: gimbals read 0, the platform follows the body, "
           "the FIM is off; at removal the platform is re-initialised (L-14).", "B336",
           {"imu.cage_insert": 1.0}, _BOOL_FAIL1),
        _m(g, "imu-coarse-align-fail", "Coarse align enable does not reach the IMU: a coarse alignment (L-30) does not "
           "slew.", "B335", {"imu.coarse_align_available": 0.0}, _BOOL_FAIL0),
        _m(g, "imu-fine-align-fail", "Fine align enable does not reach the IMU: a fine alignment (L-31) does not "
           "slew.", "B399", {"imu.fine_align_available": 0.0}, _BOOL_FAIL0),
    ]
    g = "Disturbing functions (L-13, shapes L-13d)"
    rate = [0.1 * DEG, 0.0, 0.0]
    out += [
        _m(g, "imu-spin-loss-disturbance", "While the spin supply is lost (1 - B325 B326) the platform turns at these "
           "Euler rates (theta, psi, phi) (preset 0.1 deg/s in theta); insert with a spin-supply loss.",
           "L-13 theta1(t)", {"imu.spin_supply_loss_rates_radps": rate}, "any (3,) rad/s"),
        _m(g, "imu-reference-loss-disturbance", "While the 3.2 kc reference is lost (1 - B320) the platform turns at "
           "these Euler rates (preset 0.1 deg/s in theta); insert with a 3.2 kc or power loss.",
           "L-13 theta2(t)", {"imu.reference_loss_rates_radps": rate}, "any (3,) rad/s"),
        _m(g, "imu-amplifier-loss-disturbance", "While 3.2 kc, 800 cps or -28 VDC to the amplifiers is lost "
           "(1 - B320 B321 B322) the platform turns at these Euler rates (preset 0.1 deg/s in theta).",
           "L-13 theta3(t)", {"imu.amplifier_loss_rates_radps": rate}, "any (3,) rad/s"),
        _m(g, "imu-disturbance-step", "The three disturbing functions act only from imu.disturbance_start_s on "
           "(set it to the insertion time).", "L-13d", {"imu.disturbance_shape": [1.0, 1.0, 1.0]},
           "shape codes 0 constant, 1 step, 2 ramp, 3 sinusoid"),
        _m(g, "imu-disturbance-ramp", "The disturbing rates grow linearly from imu.disturbance_start_s, reaching the "
           "set rate after imu.disturbance_period_s (preset 60 s).", "L-13d",
           {"imu.disturbance_shape": [2.0, 2.0, 2.0], "imu.disturbance_period_s": [60.0, 60.0, 60.0]},
           "shape codes 0-3; period > 0 s"),
        _m(g, "imu-disturbance-sinusoid", "The disturbing rates oscillate as sin(2 pi (t - t0)/T) from "
           "imu.disturbance_start_s with period imu.disturbance_period_s (preset 60 s).", "L-13d",
           {"imu.disturbance_shape": [3.0, 3.0, 3.0], "imu.disturbance_period_s": [60.0, 60.0, 60.0]},
           "shape codes 0-3; period > 0 s"),
    ]
    g = "Gyros, accelerometers, temperature (L-20 ... L-26)"
    for i, a in enumerate(_AXES):
        out.append(_m(g, f"gyro-{a}-drift", f"The {a.upper()} gyro drifts at a fixed 100 meru (1.5 deg/h) more (an "
                      "instrument malfunction by altered constants, sheet L-2).", "L-26 R",
                      {f"imu.gyro.fixed_drift_meru[{i}]": 100.0}, "any meru"))
    for i, a in enumerate(_AXES):
        out.append(_m(g, f"accel-{a}-bias", f"The {a.upper()} accelerometer reads 0.01 m/s^2 (1 mg) high.", "L-22 C",
                      {f"imu.accel.bias_mps2[{i}]": 0.01}, "any m/s^2"))
    for i, a in enumerate(_AXES):
        out.append(_m(g, f"pipa-{a}-fail", f"The {a.upper()} PIPA increments fail: its delta-V (and pulse count) "
                      "stays zero.", f"B{406 + i}", {f"imu.accel.b{406 + i}_{a}_increment_pass": 0.0}, _BOOL_FAIL0))
    for i, a in enumerate(_AXES):
        out.append(_m(g, f"pipa-{a}-degrade", f"The {a.upper()} PIPA is partially degraded: 0.1 m/s is added to "
                      "each 2-s increment.", f"B{409 + i}",
                      {f"imu.accel.b{409 + i}_{a}_partial_degrade": 1.0, f"imu.accel.imputed_error_mps[{i}]": 0.1},
                      "boolean 0/1; imputed error any m/s per computer cycle"))
    for i, a in enumerate(_AXES):
        out.append(_m(g, f"accel-{a}-output-zero", f"The {a.upper()} accelerometer output is zeroed (the coast "
                      "switch): no PIPA pulses on that axis.", f"B{412 + i}",
                      {f"imu.accel.b{412 + i}_{a}_output_on": 0.0}, _BOOL_FAIL0))
    for i, a in enumerate(_AXES):
        out.append(_m(g, f"pipa-{a}-limit-fail", f"The {a.upper()} increment-limit check fails (upper limit below "
                      f"any increment): B{12 + i} and B18 are set at the next computer cycle.", f"B{12 + i}",
                      {f"imu.accel.k_upper_mps[{i}]": -1.0e12}, "m/s (default 64)"))
    out += [
        _m(g, "pipa-fail", "The PIPA-fail discrete B18 is inserted whatever B12-B14.", "B18",
           {"imu.accel.b18_pipa_fail_insert": 1.0}, _BOOL_FAIL1),
        _m(g, "imu-glycol-fail", "The glycol coolant fails: the IMU heats at 0.01 F/s and B5 (TEMP) comes on after "
           "500 s.", "B627 (L-21b)", {"imu.temperature.b627_glycol_failed": 1.0}, _BOOL_FAIL1),
        _m(g, "imu-temp-out-of-limits", "The temperature limit drops to 0 F: B5 (IMU temperature out of limits) is "
           "set at once.", "B5 (L-22a)", {"imu.temperature.limit_degf": 0.0}, "F >= 0 (default 5)"),
    ]
    g = "CDUs (B51-B53, B60)"
    for gim, i, b, field in _GIMBALS:
        base = {f"imu.cdu.{field}": 1.0}
        out += [
            _m(g, f"cdu-{gim}-cos-loss", f"The {gim}-gimbal CDU loses cos(theta - psi) and nulls on the false zero: it "
               f"reads the angle + 180 deg; B60 is set.", b, {**base, f"imu.cdu.disturbance_offset_rad[{i}]": math.pi},
               "boolean 0/1; offset any rad"),
            _m(g, f"cdu-{gim}-fine-error", f"The {gim}-gimbal CDU fine error is too high: it reads 1 deg off; B60 is "
               "set.", b, {**base, f"imu.cdu.disturbance_offset_rad[{i}]": 1.0 * DEG}, "boolean 0/1; offset any rad"),
            _m(g, f"cdu-{gim}-coarse-error", f"The {gim}-gimbal CDU coarse error is too high: it reads 20 deg off; B60 "
               "is set.", b, {**base, f"imu.cdu.disturbance_offset_rad[{i}]": 20.0 * DEG},
               "boolean 0/1; offset any rad"),
            _m(g, f"cdu-{gim}-read-counter", f"The {gim}-gimbal CDU read counter stops: it holds its last count; B60 "
               "is set.", b, {**base, f"imu.cdu.read_counter_hold[{i}]": 1.0}, "boolean 0/1"),
        ]
    out.append(_m(g, "cdu-hvdc-loss", "HVDC to the CDUs is lost: every counter reads 0 and B60 is set.", "B60",
                  {"imu.cdu.hvdc_loss": 1.0}, _BOOL_FAIL1))
    g = "Landing radar"
    out += [
        _m(g, "lr-fail", "The landing radar fails: no data good, every output 0, so the LGC takes no radar update "
           "(delta-H stops updating).", "", {"landing_radar.failed": 1.0}, _BOOL_FAIL1),
        _m(g, "lr-altitude-fail", "The altimeter channel fails: altitude data never good, velocity unaffected.", "",
           {"landing_radar.altitude_failed": 1.0}, _BOOL_FAIL1),
        _m(g, "lr-velocity-fail", "The velocity channel fails: velocity data never good, altitude unaffected.", "",
           {"landing_radar.velocity_failed": 1.0}, _BOOL_FAIL1),
        _m(g, "lr-dropouts", "Each reading's altitude and velocity data drop out with probability 0.5.", "",
           {"landing_radar.dropout_probability": 0.5}, "probability in [0, 1]"),
        _m(g, "lr-antenna-stuck", "The antenna drive fails: the antenna stays in position 1 (the LGC raises 00523 "
           "when it asks for position 2).", "", {"landing_radar.antenna_stuck": 1.0}, _BOOL_FAIL1),
    ]
    g = "Rendezvous radar (scenarios with program 3)"
    out += [
        _m(g, "rr-fail", "The rendezvous radar fails: no signal, no data good, every output 0, so the LGC takes no "
           "RR observation (its covariance grows).", "", {"rendezvous_radar.failed": 1.0}, _BOOL_FAIL1),
        _m(g, "rr-transponder-off", "The CSM's transponder is off: the radar finds no signal to lock on.", "",
           {"rendezvous_radar.transponder_on": 0.0}, _BOOL_FAIL0),
        _m(g, "rr-range-bias", "The radar's range reads 100 m long (a constant bias the 9-state estimator can "
           "estimate).", "", {"rendezvous_radar.range_bias_m": 100.0}, "any m"),
        _m(g, "rr-shaft-bias", "The shaft angle reads 5 mrad off (the estimator's angle biases).", "",
           {"rendezvous_radar.shaft_bias_rad": 0.005}, "any rad"),
    ]
    g = "Engines"
    out += [
        _m(g, "dps-fail", "The descent engine will not fire, or shuts down: no DPS thrust whatever the command.", "",
           {"propulsion.dps_failed": 1.0}, _BOOL_FAIL1),
        _m(g, "dps-throttle-stuck", "The DPS throttle sticks at the full-throttle position (0.93) whatever the "
           "command while the engine is on.", "",
           {"propulsion.dps_throttle_stuck": 1.0, "propulsion.dps_stuck_throttle": 0.93},
           "boolean 0/1; stuck fraction in [0.10, 0.93]"),
        _m(g, "aps-fail", "The ascent engine will not fire, or shuts down: no APS thrust.", "",
           {"propulsion.aps_failed": 1.0}, _BOOL_FAIL1),
    ]
    g = "RCS jets (16: quads I-IV, four jets each)"
    for j in range(16):
        q, k = _QUADS[j // 4], _JET_KIND[j % 4]
        out.append(_m(g, f"rcs-jet-{j + 1:02d}-failed-off", f"Jet {j + 1} (quad {q}, {k}) fails off: it never "
                      "fires.", "", {f"propulsion.rcs_jet_enabled[{j}]": 0.0}, _BOOL_FAIL0))
    for j in range(16):
        q, k = _QUADS[j // 4], _JET_KIND[j % 4]
        out.append(_m(g, f"rcs-jet-{j + 1:02d}-stuck-on", f"Jet {j + 1} (quad {q}, {k}) sticks on: it fires every "
                      "frame (failed off wins).", "", {f"propulsion.rcs_jet_stuck_on[{j}]": 1.0}, _BOOL_FAIL1))
    g = "LGC"
    out.append(_m(g, "lgc-cycle-steal", "Outside counter increments take 12 % (preset) of the LGC's memory cycles, "
                  "as the rendezvous-radar CDU counters did on Apollo 11: during powered flight the executive "
                  "overflows and raises 01202.", "", {"lgc.alarms.cycle_steal_fraction": 0.12}, "fraction in [0, 1)"))
    return out


MALFUNCTIONS: tuple[Malfunction, ...] = tuple(_catalogue())
BY_NAME: dict[str, Malfunction] = {m.name: m for m in MALFUNCTIONS}
assert len(BY_NAME) == len(MALFUNCTIONS), "duplicate malfunction names"


def get(name: str) -> Malfunction:
    try:
        return BY_NAME[name]
    except KeyError:
        near = difflib.get_close_matches(name, list(BY_NAME), n=3)
        hint = f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ""
        raise KeyError(f"unknown malfunction {name!r}{hint} (`lemsim malfunctions` lists them)") from None


def leaves_of(name: str) -> dict[str, float]:
    """``{slot: failed value}`` of ``name`` with one scalar per slot, as the event table takes them:
    a vector value on a whole leaf becomes one ``path[i]`` slot per element."""
    out: dict[str, float] = {}
    for path, value in get(name).sets.items():
        if np.ndim(value) == 0:
            out[path] = float(value)
        else:
            out.update({f"{path}[{i}]": float(x) for i, x in enumerate(np.asarray(value, float).ravel())})
    return out


def insert(params, name: str):
    """``params`` with the malfunction ``name`` inserted (every leaf at its failed value)."""
    for path, value in get(name).sets.items():
        params = set_path(params, path, value)
    return params


def removed_values(name: str, nominal_params, still_inserted=()) -> dict[str, float]:
    """``{slot: value}`` that removing ``name`` sets (slots as :func:`leaves_of` spells them):
    each of its leaves back to its value in ``nominal_params`` — unless a malfunction of
    ``still_inserted`` (names, in the order they were inserted) sets it too (the CDU entries
    share their B52/B51/B53 flags and offsets, the disturbing functions their shape and period):
    then that one's failed value, the latest inserted winning, as if those had been inserted
    again in their order."""
    out = {k: float(np.asarray(get_path(nominal_params, k))) for k in leaves_of(name)}
    for other in still_inserted:
        if other != name:
            out.update({k: v for k, v in leaves_of(other).items() if k in out})
    return out


def remove(params, name: str, nominal_params, still_inserted=()):
    """``params`` with ``name`` removed (:func:`removed_values`: its leaves back to their values
    in ``nominal_params``, but those a malfunction of ``still_inserted`` also sets)."""
    for slot, value in removed_values(name, nominal_params, still_inserted).items():
        params = set_path(params, slot, value)
    return params


# --- the document -------------------------------------------------------------------------------

_DOC_HEAD = """# Malfunction catalogue

Generated from `src/lemsim/sim/malfunctions.py` by
`python -m lemsim.sim.malfunctions > docs/malfunctions.md` (a test keeps the two equal);
`lemsim malfunctions` lists the same entries.

Each entry is a set of `{path: failed value}` on `SimParams` (paths from its root as
`lemsim.pytree.replace_path` spells them; an array element as `path[i]`). Every leaf is read
from the params by the step in every frame, so an event or the station inserts a malfunction
mid-run by setting the leaves and removes it by setting them back to the scenario's values —
but a leaf another entry still inserted also sets (the CDU entries share their fail flags and
offsets, the disturbing functions their shape and period) keeps the latest inserted one's value.
Entries on the landing radar and the LGC need a scenario with an `[lgc]` section. Rendezvous-radar
failures come when that radar is part of the executive: the sensor model
(`sensors/rendezvous_radar.py`, with `failed`, `transponder_on` and bias leaves) exists, but
`SimParams` does not carry it yet.

## What the seed specifies, and what was reconstructed

* **B325, B326** (the two phases of the gyro spin supply) are distinct: as the OCR reads the
  table, B326 = B325 B323, so one phase could not be lost alone. Both phases are made from the
  800 cps supply, so B325 = B321 B323 A0 and B326 = B321 B323 A90 with the malfunction booleans
  A0, A90 (`imu.psa.spin_phase0_available`, `…phase90…`). Physics of one phase lost
  (reconstruction): the two-phase synchronous wheel motor then sees a pulsating field (two
  counter-rotating halves); a wheel at speed keeps running near synchronous speed as a
  single-phase motor with about half its pull-in torque (it could not restart), so its angular
  momentum and the torquer scale factor change little. What shows is the FIM (the seed's
  "loss of either or both of gyro spin supply" sets B330) and the seed's disturbing function
  θ1(t)… of L-13, gated by 1 − B325 B326.
* **B322** (−28 VDC) now gates the PSA amplifiers: no coarse-align slew, and the amplifier-loss
  disturbing function θ3(t)… acts with the gate 1 − B320 B321 B322. **B324** (standby +28 VDC)
  gates the temperature controller: the optional recovery toward nominal temperature needs it.
  Both are reconstructions (the seed's power-destination figure II-4-1 is lost in the OCR).
* **Disturbing functions** (L-13, seed §II.A.1.c: "arbitrary time dependent elements θ(t), ψ(t),
  φ(t)"): each of the three is its rate vector times a shape s(t) (L-13d,
  `imu.disturbance_shape`, `…start_s`, `…period_s`): 0 constant (the default, unchanged
  behaviour), 1 step at t₀, 2 ramp (t − t₀)/T, 3 sinusoid sin 2π(t − t₀)/T.
* **B330, B60, B18, B5 and the gimbal-lock warning** are now read by the LGC
  (`src/lemsim/lgc/alarms.py`).

## How the LGC reacts (`lgc/alarms.py`)

Alarm codes below are the flight software's (octal): the LM program Sundance 306 (Apollo 9)
alarm list in `ASSEMBLY_AND_OPERATION_INFORMATION.agc` as transcribed by the Virtual AGC project
(the same texts are in Comanche 055's list):

| code | text in the list | set by | raised here when |
|---|---|---|---|
| 00214 | PROGRAM USING IMU WHEN TURNED OFF | T4RUPT | a powered-flight program runs with IMU operate power off (B323 = 0) |
| 00523 | LR ANTENNA DIDN'T ACHIEVE POSITION 2 | V61 | the LGC asks for position 2 and the reading reports another (`lr-antenna-stuck`) |
| 00777 | PIPA FAIL CAUSED THE ISS WARNING | T4RUPT | B18 |
| 03777 | ICDU FAIL CAUSED THE ISS WARNING | T4RUPT | B60 |
| 04777 | ICDU, PIPA FAILS CAUSED THE ISS WARNING | T4RUPT | B60 and B18 |
| 07777 | IMU FAIL CAUSED THE ISS WARNING | T4RUPT | B330 |
| 10777 | IMU, PIPA FAILS CAUSED THE ISS WARNING | T4RUPT | B330 and B18 |
| 13777 | IMU, ICDU FAILS CAUSED THE ISS WARNING | T4RUPT | B330 and B60 |
| 14777 | IMU, ICDU, PIPA FAILS CAUSED THE ISS WARNING | T4RUPT | all three |
| 01202 | EXECUTIVE OVERFLOW - NO CORE SETS | EXEC (BAILOUT) | the load model's backlog exceeds its capacity (`lgc-cycle-steal`) |

The same list has 00210 IMU NOT OPERATING (IMU mode switching) and 01201 EXECUTIVE OVERFLOW - NO
VAC AREAS, not raised by this model. On Apollo 11 the descent continued through 1201/1202
alarms: BAILOUT is a software restart that keeps the protected jobs.

Lamps (telemetry `lgc.*_light`, `lgc.iss_warning`): PROG from the first alarm; ISS warning =
B330 ∨ B60 ∨ B18; NO ATT = IMU off, caged, B330 or B60; GIMBAL LOCK = |middle gimbal| ≥ 70°;
TEMP = B5; ALT / VEL = descent guidance with the radar in use and its altitude / velocity data
not good. The lamp logic and the reactions are this model's choices:

* NO ATT: the DAP fires no attitude jets (`lgc.alarms.dap_off_without_attitude`; the crew's
  translation commands still go through), the crew must take over attitude control;
* B18: the navigation takes no PIPA ΔV while it is set and coasts on its gravity model
  (`lgc.alarms.coast_on_pipa_fail`);
* radar data not good (failed, dropout, channel failure): the LGC does not mix them, ΔH reads 0;
* executive overflow: an alarm only (the guidance keeps running, as with Apollo 11's restarts).
  With the assumed loads (0.30 + 0.60 in powered flight) the 12 % preset of `lgc-cycle-steal`
  gives a 1.02 load and a 01202 about every 50 s (a descent with it inserted at PDI: 12 alarms).

## Catalogue
"""


def _fmt_value(v) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt_value(x) for x in v) + "]"
    return repr(float(v)) if not float(v).is_integer() or abs(float(v)) >= 1e6 else f"{float(v):g}"


def markdown() -> str:
    """The catalogue document (docs/malfunctions.md)."""
    lines = [_DOC_HEAD]
    group = None
    for m in MALFUNCTIONS:
        if m.group != group:
            group = m.group
            lines += ["", f"### {group}", "", "| name | effect | seed | sets | allowed |", "|---|---|---|---|---|"]
        sets = "<br>".join(f"`{p}` = {_fmt_value(v)}" for p, v in m.sets.items())
        lines.append(f"| `{m.name}` | {m.effect} | {m.seed_id or '—'} | {sets} | {m.allowed} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # pragma: no cover
    print(markdown(), end="")
