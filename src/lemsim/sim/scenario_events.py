"""The scenario's ``[[events]]`` and ``[[crew.timeline]]``, validated and built into an
:class:`lemsim.sim.events.EventTable`.

```toml
[[events]]                       # at a time: fail the 3.2 kc supply at PDI + 300 s
at_s = 300.0
insert = "imu-3k2-timing-loss"   # a malfunction of the catalogue (lemsim malfunctions)

[[events]]                       # on a condition, once: the landing radar fails below 3,000 m
when = "lgc.altitude_m < 3000"
set = { "landing_radar.failed" = 1.0 }

[[events]]                       # while a condition holds: radar data lost below 30 m
when = "true.altitude_m < 30"
repeat = "while"
set = { "landing_radar.failed" = 1.0 }

[crew]                           # the crew's inputs as a time series (a scripted pilot)
timeline = [
  { t_s = 700.0, input = "rod_clicks", value = -1.0 },
  { t_s = 712.0, input = "engine_stop", value = 1.0 },
]
```

A trigger is ``at_s`` (the first frame starting at or after it), ``when`` (``CHANNEL OP NUMBER``
with any telemetry channel and one of ``< <= > >=``; the value the previous frame's telemetry
shows), or both (the condition from ``at_s`` on). An action is ``insert`` / ``remove`` (a
malfunction: its leaves set to their failed values, or back to the scenario's values), ``set``
(parameter paths from the SimParams root, ``"propulsion.rcs_jet_enabled[3]"`` for one element)
or ``crew`` (crew inputs, :data:`lemsim.sim.events.CREW_INPUTS`; click inputs add).
"""

from __future__ import annotations

import difflib
import re
from typing import Literal

import jax.numpy as jnp
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from lemsim.sim import events as ev

_WHEN = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_.]*)\s*(<=|>=|<|>)\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*$")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def parse_condition(text: str) -> tuple[str, str, float]:
    """``"lgc.altitude_m < 3000"`` -> ``("lgc.altitude_m", "<", 3000.0)``; the channel must exist."""
    from lemsim.sim.telemetry import channel_map

    m = _WHEN.match(text)
    if m is None:
        raise ValueError(f"{text!r} is not a condition: write CHANNEL OP NUMBER with OP one of < <= > >=, "
                         "e.g. 'lgc.altitude_m < 3000'")
    name, op, num = m.group(1), m.group(2), float(m.group(3))
    known = channel_map()
    if name not in known:
        near = difflib.get_close_matches(name, list(known), n=3, cutoff=0.6)
        hint = f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ""
        raise ValueError(f"no telemetry channel {name!r}{hint} (lemsim channels lists them)")
    if not np.isfinite(num):
        raise ValueError(f"{text!r}: the threshold must be finite")
    return name, op, num


class EventSpec(_Model):
    """One scenario event: a trigger and an action (see the module docstring)."""

    at_s: float | None = Field(None, ge=0.0, le=30 * 86400.0,
                               description="Fire in the first frame starting at or after this time (s from the epoch).")
    when: str | None = Field(None, max_length=200,
                             description="Condition 'CHANNEL OP NUMBER' (OP: < <= > >=) on a telemetry channel.")
    repeat: Literal["once", "while"] = Field(
        "once", description="once: fire in the first frame the trigger holds; while: hold the values in "
                            "every frame the condition holds and give them back when it stops.")
    insert: str | None = Field(None, max_length=64, description="Malfunction to insert (lemsim malfunctions).")
    remove: str | None = Field(None, max_length=64, description="Malfunction to remove (back to the scenario's values).")
    set: dict[str, float] | None = Field(None, description="Parameter paths to set, e.g. "
                                                            "{\"imu.psa.b303_800_pps\" = 0.0}.")
    crew: dict[str, float] | None = Field(None, description="Crew inputs to apply, e.g. {rod_clicks = -1}.")
    label: str = Field("", max_length=120, description="A name for the event in the outputs.")
    armed: bool = Field(True, description="false: the event never fires unless a dispersion "
                                          "(events.active[k]) or the station arms it.")

    @field_validator("when")
    @classmethod
    def _when(cls, v):
        if v is not None:
            parse_condition(v)
        return v

    @field_validator("crew")
    @classmethod
    def _crew(cls, v):
        for name, value in (v or {}).items():
            if name not in ev.CREW_INPUTS:
                near = difflib.get_close_matches(name, list(ev.CREW_INPUTS), n=3, cutoff=0.5)
                hint = f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ""
                raise ValueError(f"no crew input {name!r}{hint}; inputs: {', '.join(ev.CREW_INPUTS)}")
            why = ev.crew_value_problem(name, value)
            if why:
                raise ValueError(why)
        return v

    @model_validator(mode="after")
    def _shape(self):
        if self.at_s is None and self.when is None:
            raise ValueError("an event needs a trigger: at_s, when, or both")
        actions = [a for a in ("insert", "remove", "set", "crew") if getattr(self, a)]
        if not actions:
            raise ValueError("an event needs an action: insert, remove, set or crew")
        if self.repeat == "while":
            if self.when is None:
                raise ValueError("repeat = 'while' needs a condition (when)")
            clicks = [n for n in (self.crew or {}) if ev.CREW_INPUTS[n][0] == "add"]
            if clicks:
                raise ValueError(f"repeat = 'while' cannot drive click inputs ({', '.join(clicks)})")
        return self


class TimelineRow(_Model):
    t_s: float = Field(ge=0.0, le=30 * 86400.0, description="Time of the input (s from the epoch).")
    input: str = Field(description="Crew input name (lemsim.sim.events.CREW_INPUTS).")
    value: float = Field(description="Its value (click inputs: the number of clicks, signed).")

    @field_validator("input")
    @classmethod
    def _input(cls, v):
        if v not in ev.CREW_INPUTS:
            near = difflib.get_close_matches(v, list(ev.CREW_INPUTS), n=3, cutoff=0.5)
            hint = f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ""
            raise ValueError(f"no crew input {v!r}{hint}; inputs: {', '.join(ev.CREW_INPUTS)}")
        return v

    @model_validator(mode="after")
    def _value(self):
        why = ev.crew_value_problem(self.input, self.value)
        if why:
            raise ValueError(why)
        return self


class CrewSection(_Model):
    timeline: list[TimelineRow] = Field(default_factory=list, max_length=4096,
                                        description="Scheduled crew inputs (t_s, input, value), replayed exactly.")


def malfunction_leaves(name: str) -> dict[str, float]:
    """The ``{slot: failed value}`` of a catalogue malfunction (KeyError naming near names)."""
    from lemsim.sim import malfunctions

    return malfunctions.leaves_of(name)


def restore_rows(rows) -> tuple:
    """``EventTable.row_restore`` of ``build_table``'s rows: for each ``once`` remove row of a
    malfunction on a slot that another malfunction's ``once`` insert rows also set, those insert
    rows with the remove rows of their malfunction on the slot; () for every other row."""
    out = []
    for row in rows:
        slot, repeat, malf = row[1], row[7], row[10]
        if not malf or malf[0] != -1 or repeat != "once":
            out.append(())
            continue
        cands = []
        for j, rj in enumerate(rows):
            if rj[1] == slot and rj[10] and rj[10][0] == 1 and rj[10][1] != malf[1] and rj[7] == "once":
                removes = tuple(r for r, rr in enumerate(rows) if rr[1] == slot and rr[10] == (-1, rj[10][1]))
                cands.append((j, removes))
        out.append(tuple(cands))
    return tuple(out)


def build_table(specs: list[EventSpec], timeline: list[TimelineRow], params, absent_channels=frozenset()):
    """(EventTable, initial SwitchState) for the scenario's events and crew timeline, or
    (None, None) when it has neither. Raises ``ScenarioError`` naming the event and the slot —
    also for a condition on a channel of a part the scenario does not have (``absent_channels``:
    they read 0) and for the LGC's crew inputs (``LGC_CREW_INPUTS``) without a running LGC."""
    from lemsim.sim.scenario import ScenarioError

    lgc_runs = params.lgc is not None and float(params.lgc.enabled) > 0.5
    for i, e in enumerate(specs):
        if e.when is not None and parse_condition(e.when)[0] in absent_channels:
            raise ScenarioError(f"events[{i}].when: {parse_condition(e.when)[0]} is a channel of a part this "
                                f"scenario does not have (it reads 0)")
        for name in e.crew or {}:
            if name in ev.LGC_CREW_INPUTS and not lgc_runs:
                raise ScenarioError(f"events[{i}].crew.{name}: an input of the LGC, which this scenario does not run")
    for j, r in enumerate(timeline):
        if r.input in ev.LGC_CREW_INPUTS and not lgc_runs:
            raise ScenarioError(f"crew.timeline[{j}].input: {r.input} is an input of the LGC, which this scenario "
                                f"does not run")

    rows = []      # (label, slot, channel, op, threshold, at_s, mode, repeat, value, armed, malfunction)
    for i, e in enumerate(specs):
        where = f"events[{i}]"
        ch, op, th = ("", "<", 0.0) if e.when is None else parse_condition(e.when)
        at = -np.inf if e.at_s is None else e.at_s
        base = e.label or f"event {i}"
        actions: list[tuple[str, str, float, tuple]] = []     # (what, slot, value, (±1, malfunction))
        try:
            if e.insert:
                actions += [(f"insert {e.insert}", k, v, (1, e.insert))
                            for k, v in malfunction_leaves(e.insert).items()]
            if e.remove:
                actions += [(f"remove {e.remove}", k, None, (-1, e.remove)) for k in malfunction_leaves(e.remove)]
        except KeyError as exc:
            raise ScenarioError(f"{where}: {exc.args[0]}") from None
        actions += [("set", k, v, ()) for k, v in (e.set or {}).items()]
        actions += [("crew", f"crew.{k}", v, ()) for k, v in (e.crew or {}).items()]
        for what, slot, value, malf in actions:
            try:
                nominal = ev.slot_value(params, slot)
            except (KeyError, ValueError) as exc:
                hint = ""
                if isinstance(exc, KeyError) and not ev.is_crew_slot(slot):
                    from lemsim.pytree import leaf_paths
                    from lemsim.sim.scenario import did_you_mean

                    hint = did_you_mean(slot.split("[")[0], leaf_paths(params))
                raise ScenarioError(f"{where}: {slot}: {exc.args[0]}{hint}") from None
            mode = ev.CREW_INPUTS[slot[5:]][0] if ev.is_crew_slot(slot) else "set"
            rows.append((f"{base}: {what} {slot}", slot, ch, op, th, at, mode, e.repeat,
                         nominal if value is None else value, 1.0 if e.armed else 0.0, malf))
    for j, r in enumerate(timeline):
        slot = f"crew.{r.input}"
        rows.append((f"crew timeline {j}: {r.input} = {r.value:g} at {r.t_s:g} s", slot, "", "<", 0.0, r.t_s,
                     ev.CREW_INPUTS[r.input][0], "once", r.value, 1.0, ()))
    if not rows:
        return None, None
    slots = tuple(dict.fromkeys(r[1] for r in rows))
    f = lambda x: jnp.asarray(x, jnp.float64)  # noqa: E731
    table = ev.EventTable(
        at_s=f([r[5] for r in rows]), op=f([ev.OPS[r[3]] for r in rows]), threshold=f([r[4] for r in rows]),
        value=f([r[8] for r in rows]), active=f([r[9] for r in rows]), slots=slots,
        row_slot=tuple(slots.index(r[1]) for r in rows), row_channel=tuple(r[2] for r in rows),
        row_mode=tuple(r[6] for r in rows), row_repeat=tuple(r[7] for r in rows),
        labels=tuple(r[0] for r in rows), row_restore=restore_rows(rows))
    nominal = [ev.slot_value(params, s) for s in slots]
    return table, ev.initial_switches(table, nominal)
