"""Events and switches: what changes during a run, as data inside the compiled loop.

A run's *slots* are the values an event may change: parameter leaves of :class:`SimParams`
(``"imu.psa.b303_800_pps"``, ``"propulsion.rcs_jet_enabled[3]"`` — an element of an array leaf in brackets)
and the crew's inputs (``"crew.throttle"``, ``"crew.rod_clicks"`` …, :data:`CREW_INPUTS`). Their
current values are carried in the state (:class:`SwitchState`), so an event, a snapshot or the
station changes them between frames without a recompile; at the start of every frame
:func:`effective_params` writes the parameter slots into the params every subsystem sees.

An :class:`EventTable` (``SimParams.events``) is a fixed set of rows. A row fires in the first
frame whose start time is at or after ``at_s`` and at whose start its condition holds (a
telemetry channel — any channel of the registry — compared with a threshold; the channel's value
is the one the previous frame's telemetry shows); ``once`` rows fire once, ``while`` rows hold
their value in every frame their condition holds and give the slot back when it stops holding.
A row sets its slot to ``value`` or adds ``value`` to it (the crew's click inputs). Rows apply
in table order, so of two rows that set one slot in the same frame the later wins.

A malfunction's removal gives each of its slots back to the scenario's value — but a slot that
another malfunction's insert rows also set (the CDU entries share their fail flags and offsets,
the disturbing functions their shape and period: ``sim/malfunctions.py``) is given the failed
value of the latest-inserted of those still in at that frame (its ``once`` insert row fired after
every remove row of it; ties in one frame in table order), as the station's remove does: a
*restore* row (``row_restore``: its candidate insert rows and their malfunction's remove rows,
structure; which are in is found from each row's last firing time, ``SwitchState.last_fire_s``).

Tree structure (static, recompiles when changed): the slot names, each row's slot, condition
channel, mode and repeat. Data (no recompile; each member of a vmapped batch may have its own):
the trigger times, thresholds, comparison operators, values and the ``active`` flags — a Monte
Carlo draws random failure times or switches a row off by data alone.
"""

from __future__ import annotations

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np

from lemsim.pytree import pytree_dataclass, replace_path, static_field

Array = jnp.ndarray

#: The crew's inputs an event (or a crew timeline) can drive: name -> (mode, default,
#: description). ``add`` inputs are clicks, counted until the LGC reads them at its next 2-s
#: sampling instant and then cleared.
CREW_INPUTS: dict[str, tuple[str, float, str]] = {
    "throttle_manual": ("set", 0.0, "Throttle in manual (1): the DPS thrust follows crew.throttle instead of "
                                    "the LGC's or the sequencer's command (the engine is still switched by them)."),
    "throttle": ("set", 0.0, "Manual throttle position, fraction of the rated DPS thrust (used while "
                             "crew.throttle_manual is 1; the DPS's throttle limits apply)."),
    "engine_stop": ("set", 0.0, "ENGINE STOP pressed (1): the DPS is cut off, and the LGC's descent goes to its "
                                "touchdown phase (as the scripted crew's stop after the contact light)."),
    "rod_mode": ("set", 0.0, "Rate-of-descent (P66) mode switch in (1), together with the scripted crew's."),
    "rod_clicks": ("add", 0.0, "Rate-of-descent switch clicks (+1 up, −1 down), added to the scripted crew's "
                               "at the LGC's next cycle."),
    "stage": ("set", 0.0, "STAGE (1): the descent stage is left behind (irreversible)."),
    "abort": ("set", 0.0, "ABORT pushed (1): during a powered descent the LGC switches to ascent guidance "
                          "(mode (b)) on the DPS at the full-throttle position (lgc/computer.py)."),
    "abort_stage": ("set", 0.0, "ABORT STAGE pushed (1): during a powered descent (also after an ABORT) the LGC "
                                "stages, ignites the APS and flies ascent guidance (mode (b))."),
    "lpd_clicks": ("add", 0.0, "Landing-point-designator clicks of the attitude controller (+1 forward: the "
                               "site moves downrange one LPD step, lgc.lpd_click_rad), read at the LGC's next cycle "
                               "in the visibility phase."),
    "attitude_hold": ("set", 0.0, "PGNS mode attitude hold (1): the DAP holds the attitude of the moment it was "
                                  "selected, turned by the attitude controller's rate command; 0: automatic."),
    "aca_rate_x_degps": ("set", 0.0, "Attitude controller rate command about body X (roll about the thrust axis), "
                                     "in attitude hold; without the LGC the controller fires the jets directly, its deflection "
                                     "this over 20 deg/s (sim/crew.py ACA_FULL_RATE_DEGPS)."),
    "aca_rate_y_degps": ("set", 0.0, "Attitude controller rate command about body Y (pitch), in attitude hold."),
    "aca_rate_z_degps": ("set", 0.0, "Attitude controller rate command about body Z, in attitude hold."),
    "ttca_x": ("set", 0.0, "Translation controller along body X (−1, 0, +1): the DAP (or, without the LGC, the controller "
                           "itself) fires the jets that push that way."),
    "ttca_y": ("set", 0.0, "Translation controller along body Y (−1, 0, +1)."),
    "ttca_z": ("set", 0.0, "Translation controller along body Z (−1, 0, +1)."),
}

#: What a scenario may give each crew input (``sim/scenario_events.py`` checks it): a switch 0 or
#: 1, the translation controller −1, 0 or +1, clicks whole numbers, a range otherwise.
CREW_INPUT_VALUES: dict[str, tuple] = {
    **{k: ("one of", (0.0, 1.0)) for k in ("throttle_manual", "engine_stop", "rod_mode", "stage", "abort",
                                           "abort_stage", "attitude_hold")},
    "throttle": ("range", (0.0, 1.0)),
    "rod_clicks": ("whole", (-100.0, 100.0)), "lpd_clicks": ("whole", (-100.0, 100.0)),
    **{f"aca_rate_{a}_degps": ("range", (-20.0, 20.0)) for a in "xyz"},
    **{f"ttca_{a}": ("one of", (-1.0, 0.0, 1.0)) for a in "xyz"},
}

#: The crew inputs only the LGC reads (a scenario without it, or with it disabled, refuses them).
LGC_CREW_INPUTS = ("rod_mode", "rod_clicks", "lpd_clicks", "attitude_hold", "abort", "abort_stage")


def crew_value_problem(name: str, value: float) -> str | None:
    """Why ``value`` is not one crew input ``name`` can take (None: it can)."""
    kind, allowed = CREW_INPUT_VALUES[name]
    if kind == "one of" and value not in allowed:
        return f"{name} = {value:g}: must be one of {', '.join(f'{a:g}' for a in allowed)}"
    if kind == "whole" and (value != round(value) or not allowed[0] <= value <= allowed[1]):
        return f"{name} = {value:g}: must be a whole number of clicks in [{allowed[0]:g}, {allowed[1]:g}]"
    if kind == "range" and not allowed[0] <= value <= allowed[1]:
        return f"{name} = {value:g}: must be in [{allowed[0]:g}, {allowed[1]:g}]"
    return None


#: Comparison operators of a condition (data: a row's operator may differ between members).
OPS = {"<": 0.0, "<=": 1.0, ">": 2.0, ">=": 3.0}

#: Parameter leaves no event may change (shared by every member of a batch; see sim/run.py).
UNSWITCHABLE = ("dt_s", "lgc.enabled")

_SLOT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*)(?:\[(\d+)\])?$")


def parse_slot(name: str) -> tuple[str, int | None]:
    """``"a.b[3]"`` -> ``("a.b", 3)``; ``"a.b"`` -> ``("a.b", None)``."""
    m = _SLOT.match(name)
    if m is None:
        raise KeyError(f"{name!r} is not a parameter path (dotted names, an optional [index])")
    return m.group(1), (None if m.group(2) is None else int(m.group(2)))


def is_crew_slot(name: str) -> bool:
    return name.startswith("crew.") and name[5:] in CREW_INPUTS


def get_path(obj, path: str):
    """The leaf at a dotted path of a pytree dataclass."""
    for part in path.split("."):
        if not dataclasses.is_dataclass(obj):
            raise KeyError(f"path {path!r} goes through a leaf (an array has no fields)")
        names = {f.name for f in dataclasses.fields(obj)}
        if part not in names:
            raise KeyError(f"{type(obj).__name__} has no field {part!r} (path {path!r})")
        obj = getattr(obj, part)
        if obj is None:
            raise KeyError(f"path {path!r}: {part!r} is not part of this scenario")
    return obj


def slot_value(p, name: str) -> float:
    """The nominal (scenario) value of a slot: the parameter's value, or a crew input's default.
    Raises KeyError/ValueError naming what is wrong with the slot."""
    if is_crew_slot(name):
        return CREW_INPUTS[name[5:]][1]
    path, idx = parse_slot(name)
    if path in UNSWITCHABLE:
        raise ValueError(f"{path!r} is shared by every member of a batch and cannot be switched during a run")
    leaf = get_path(p, path)
    if dataclasses.is_dataclass(leaf):
        raise KeyError(f"{path!r} is a group, not a parameter value")
    shape = jnp.shape(leaf)
    if idx is None:
        if shape != ():
            raise ValueError(f"{path!r} has shape {shape}: name one element, e.g. {path}[0]")
        return float(leaf)
    if len(shape) != 1 or idx >= shape[0]:
        raise ValueError(f"{name!r}: index out of range for a leaf of shape {shape}")
    return float(leaf[idx])


@pytree_dataclass
class EventTable:
    """E rows of events over S slots (see the module docstring)."""

    at_s: Array            # (E,) trigger time (−inf: from the start)
    op: Array              # (E,) comparison code (OPS) of the condition
    threshold: Array       # (E,) condition threshold
    value: Array           # (E,) the value set (or added)
    active: Array          # (E,) 1: the row is armed; 0: it never fires
    slots: tuple = static_field()         # (S,) slot names
    row_slot: tuple = static_field()      # (E,) slot index of each row
    row_channel: tuple = static_field()   # (E,) condition channel name, "" for none
    row_mode: tuple = static_field()      # (E,) "set" | "add"
    row_repeat: tuple = static_field()    # (E,) "once" | "while"
    labels: tuple = static_field()        # (E,) what each row is, for the outputs
    row_restore: tuple = static_field(default=())  # (E,) per row, () or for a restore row the
    #                      ((insert row j, (remove rows of j's malfunction on the slot)), …) it reads


@pytree_dataclass
class SwitchState:
    """The carried slot values and the event cursor."""

    values: Array          # (S,) every slot's value (``once`` rows write here)
    holding: Array         # (E,) 1 in the frames a ``while`` row's condition held
    fired: Array           # (E,) number of frames in which the row fired
    first_fire_s: Array    # (E,) start time of the first frame it fired in (inf: never)
    last_fire_s: Array     # (E,) start time of the last frame it fired in (−inf: never)


def initial_switches(table: EventTable, nominal) -> SwitchState:
    e = len(table.row_slot)
    return SwitchState(values=jnp.asarray(nominal, jnp.float64).reshape(len(table.slots)),
                       holding=jnp.zeros(e), fired=jnp.zeros(e), first_fire_s=jnp.full(e, jnp.inf, dtype=jnp.float64),
                       last_fire_s=jnp.full(e, -jnp.inf, dtype=jnp.float64))


def _last_row(table: EventTable, mask):
    """(S,) per slot, 1 + the index of the last row (in table order) that targets it where
    ``mask`` (E,) holds, 0 where none does: which row's value "the later wins" leaves in force.
    An integer maximum over the rows (a scatter-max), exact and independent of its order."""
    e, n = len(table.row_slot), len(table.slots)
    score = jnp.where(mask, jnp.arange(1, e + 1), 0)
    last = jax.ops.segment_max(score, np.asarray(table.row_slot), num_segments=n)
    return jnp.maximum(last, 0)


def _lay_over(row_value, v, last):
    """``v`` with each slot whose ``last`` row is set (``_last_row``) given that row's value
    (``row_value`` (E,): the table's values, a restore row's as found this frame)."""
    return jnp.where(last > 0, row_value[jnp.maximum(last - 1, 0)], v)


def restored_values(table: EventTable, last_fire_s):
    """(E,) the rows' values with each restore row's found from the rows' last firing times
    ``last_fire_s`` (this frame's firings in): the failed value of the latest-inserted
    malfunction still in that shares the slot (an insert row beats each remove row of its
    malfunction fired before it, or in the same frame earlier in the table; of two in, the later
    inserted, then the later row), else the scenario's value (the row's own)."""
    row_value = table.value
    for i, candidates in enumerate(table.row_restore):
        if not candidates:
            continue
        best, val = jnp.asarray(-jnp.inf), table.value[i]
        for j, removes in candidates:
            t_in = last_fire_s[j]
            still = jnp.isfinite(t_in)
            for r in removes:
                still = still & ((t_in > last_fire_s[r]) | ((t_in == last_fire_s[r]) & (j > r)))
            newer = still & (t_in >= best)
            best, val = jnp.where(newer, t_in, best), jnp.where(newer, table.value[j], val)
        row_value = row_value.at[i].set(val)
    return row_value


def current_values(table: EventTable, sw: SwitchState):
    """(S,) the slot values in force: the carried values with the holding ``while`` rows laid over
    (of two holding rows on one slot, the later in the table)."""
    is_while = np.array([r == "while" for r in table.row_repeat], dtype=bool)
    if not is_while.any():
        return sw.values
    return _lay_over(table.value, sw.values, _last_row(table, jnp.asarray(is_while) & (sw.holding > 0.5)))


def effective_params(p, sw: SwitchState | None):
    """``p`` with every parameter slot set to its value in force (``p`` itself without events).
    The slots that are elements of one array leaf are written into it at once."""
    table = getattr(p, "events", None)
    if table is None or sw is None or not table.slots:
        return p
    v = current_values(table, sw)
    leaves: dict[str, list[tuple[int, int | None]]] = {}
    for k, name in enumerate(table.slots):
        if not is_crew_slot(name):
            path, idx = parse_slot(name)
            leaves.setdefault(path, []).append((k, idx))
    for path, ks in leaves.items():
        if ks[0][1] is None:
            new = v[ks[0][0]]
        else:
            new = get_path(p, path).at[np.array([i for _, i in ks])].set(v[np.array([k for k, _ in ks])])
        p = replace_path(p, path, new)
    return p


def crew_input(p, sw: SwitchState | None, name: str):
    """The value in force of crew input ``name`` (its default when no event drives it)."""
    table = getattr(p, "events", None)
    slot = f"crew.{name}"
    if table is None or sw is None or slot not in table.slots:
        return jnp.asarray(CREW_INPUTS[name][1], jnp.float64)
    return current_values(table, sw)[table.slots.index(slot)]


def clear_crew_clicks(p, sw: SwitchState | None, read):
    """The click inputs cleared where ``read`` (the LGC has just counted them)."""
    table = getattr(p, "events", None)
    if table is None or sw is None:
        return sw
    v = sw.values
    for k, name in enumerate(table.slots):
        if is_crew_slot(name) and CREW_INPUTS[name[5:]][0] == "add":
            v = v.at[k].set(jnp.where(read, 0.0, v[k]))
    return dataclasses.replace(sw, values=v)


def channels_used(table: EventTable | None) -> tuple:
    return () if table is None else tuple(sorted({c for c in table.row_channel if c}))


def advance(table: EventTable, sw: SwitchState, t, channel_values: dict) -> SwitchState:
    """The switches for the frame starting at ``t``: each armed row whose trigger holds fires
    (``channel_values``: the condition channels at the start of the frame).

    Every row is evaluated at once (arrays over the rows). Of the ``once`` rows that fire on one
    slot in a frame the later in the table sets it; the slots that ``add`` rows drive (the
    crew's clicks) apply their rows one by one in table order, so the sums round as written."""
    e = len(table.row_slot)
    if e == 0:
        return sw
    used = channels_used(table)
    armed = (table.active > 0.5) & (t >= table.at_s)
    if used:
        xs = jnp.stack([jnp.asarray(channel_values[c], jnp.float64) for c in used])
        x = xs[np.array([used.index(c) if c else 0 for c in table.row_channel])]
        op, th = table.op, table.threshold
        cond = jnp.where(op < 0.5, x < th, jnp.where(op < 1.5, x <= th, jnp.where(op < 2.5, x > th, x >= th)))
        ok = armed & (cond | jnp.asarray(np.array([not c for c in table.row_channel], dtype=bool)))
    else:
        ok = armed
    once = np.array([r == "once" for r in table.row_repeat], dtype=bool)
    fire = ok & (jnp.asarray(~once) | (sw.fired < 0.5))
    fire_f = fire.astype(jnp.float64)
    holding = jnp.where(jnp.asarray(once), sw.holding, fire_f)
    fired = sw.fired + fire_f
    first = jnp.where(fire & ~jnp.isfinite(sw.first_fire_s), t, sw.first_fire_s)
    last_fire = jnp.where(fire, t, sw.last_fire_s)
    # once rows: set slots take the last firing row's value; add slots run their rows in order
    add_slots = {k for k, m in zip(table.row_slot, table.row_mode) if m == "add"}
    in_order = np.array([k in add_slots for k in table.row_slot], dtype=bool)
    v = sw.values
    if (once & ~in_order).any():
        v = _lay_over(restored_values(table, last_fire), v, _last_row(table, fire & jnp.asarray(once & ~in_order)))
    for i in np.nonzero(once & in_order)[0]:
        k = table.row_slot[i]
        new = v[k] + table.value[i] if table.row_mode[i] == "add" else table.value[i]
        v = v.at[k].set(jnp.where(fire[i], new, v[k]))
    return SwitchState(values=v, holding=holding, fired=fired, first_fire_s=first, last_fire_s=last_fire)


def fired_total(sw: SwitchState | None):
    """Telemetry ``sim.events_fired``: rows that have fired so far."""
    if sw is None:
        return jnp.zeros(())
    return jnp.sum(sw.fired > 0.5).astype(jnp.float64)


def record(table: EventTable | None, sw: SwitchState | None) -> list[dict]:
    """The events of a finished run, for ``summary.json`` (one entry per row)."""
    if table is None or sw is None:
        return []
    out = []
    for i, label in enumerate(table.labels):
        first = float(sw.first_fire_s[i])
        out.append({"event": label, "slot": table.slots[table.row_slot[i]],
                    "fired_frames": int(round(float(sw.fired[i]))),
                    "first_fired_s": first if first != float("inf") else None})
    return out
