"""The station's simulation engine: one thread that runs a scenario paced to the wall clock.

It runs the same jitted chunk function as batch runs (``sim.run.chunk_function``) on the same
``SimParams``/``SimState``, one base frame per call (``frames_per_chunk`` = 1, one telemetry
record), so that every command, crew input and armed malfunction acts at an exact frame and the
displays see every frame. The chunk's telemetry comes back in one transfer (the channels
stacked on the device, :func:`telemetry_packer`). The function is compiled before the clock
starts.

Modes: ``init`` (built, at the scenario's start), ``run``, ``freeze``, ``shutdown``.
Commands (HTTP or WebSocket) go to a queue and apply on the engine thread at the next chunk
boundary, so a chunk always runs on one consistent (params, state, inputs).

Pacing. After each chunk the engine sleeps until the wall time at which the chunk's end is due
(``anchor_wall + (sim_time - anchor_sim) / rate``). Overrun policy: a chunk that finishes after
its due time is *late*; the engine then does not sleep and runs the next chunk at once (catching
up), and counts it in ``late_chunks`` when it is later than one chunk. When the lag passes
``max_lag_s`` the clock is re-anchored at the present (the simulation falls behind the wall
clock instead of running a burst; counted in ``resyncs``). Rate ``max``: no sleeping at all.
Compute time per base frame (chunk call + transfer, divided by its frames) is kept for the last
``STATS_WINDOW`` chunks: p50/p99/max in ``status()``.

Recording. Each continuous stretch of simulation (from a reset or a restore to the next one) is
a *segment*: a run folder ``OUT/<scenario>-<stamp>-<n>/`` with ``telemetry.parquet`` written by
the same ``ParquetRecorder`` and provenance metadata as ``lemsim run`` (records at the
scenario's ``record_rate_hz``: every ``frames_per_record`` frames, the chunk records between
them only go to the displays), ``scenario.toml`` (the resolved scenario), ``summary.json`` and
``inputs.jsonl``: every change the station made between chunks (parameter leaves set, the crew's
``Inputs``, crew-state edits), with the frame it applied at, so :func:`replay` repeats the segment
exactly. Snapshots are kept in memory (params, state, the crew's controls, armed malfunctions)
and, with an output folder, written as ``OUT/snapshots/<scenario>-<name>.lemsnap``
(``sim/snapshot.py``): ``lemsim run --resume`` continues one in batch, and a segment that starts
at a restore names its file, so it replays too.

Crew inputs go through what a scripted run uses, the events' crew slots (``crew.*``,
sim/events.py; the station gives every scenario all of them with inert ``[crew.timeline]`` rows,
see :func:`with_crew_slots`, and sets their values in ``SimState.switches`` between chunks, with
the slot's own meaning: ``set`` inputs take the value, ``add`` inputs — clicks — add it,
:func:`apply_crew`): the throttle (manual), ENGINE STOP, the rate-of-descent switch and clicks,
the landing-point designator clicks, PGNS attitude hold, the attitude controller (with the LGC
the DAP's rate command; without it the controller fires the jets directly, sim/step.py), the
translation controller, STAGE, ABORT and ABORT STAGE. The per-frame ``Inputs`` stay
``Inputs.none()``, as in a scripted run, so a recorded segment is a ``[crew] timeline``
(:func:`timeline_scenario`) and ``lemsim run`` of it flies the same frames.

Malfunctions set their parameter leaves between frames (a leaf the scenario's events drive is a
slot: its value is set in the switches instead). An armed one is checked on every frame's
telemetry record on the host and acts from the next frame on, which is the scenario events'
rule (a condition holds at a frame's start when the previous frame's telemetry shows it; for
``time_s >= T`` that is the first frame starting at or after T): frame-exact, on any channel,
and logged with its frame, so the replay and :func:`timeline_scenario` repeat it.
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import json
import math
import queue
import threading
import time
import zlib
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from lemsim.pytree import replace_path, strong_types
from lemsim.sim import events as events_mod
from lemsim.sim import scenario as scenario_mod
from lemsim.sim.provenance import run_metadata, scenario_toml
from lemsim.sim.recorder import ParquetRecorder
from lemsim.sim.run import chunk_function, initial_telemetry
from lemsim.sim.crew import ACA_FULL_RATE_DEGPS
from lemsim.sim.state import Inputs
from lemsim.sim import malfunctions as malf_registry
from lemsim.station.malfunctions import Malfunction, catalogue, get_leaf, set_leaf

MODES = ("init", "run", "freeze", "shutdown")
RATES = {"1": 1.0, "2": 2.0, "10": 10.0, "max": math.inf}
STATS_WINDOW = 4000
MAX_SNAPSHOTS = 32
MAX_ARMED = 32
_OPS = {"<": np.less, "<=": np.less_equal, ">": np.greater, ">=": np.greater_equal}


class CommandError(ValueError):
    """A command the engine refuses (unknown name, wrong mode); the message goes to the client."""


def station_scenarios() -> list[str]:
    """Built-in scenarios the station can fly (the alignment procedures run as batch only)."""
    return [n for n in scenario_mod.builtin_names() if scenario_mod.load(n).alignment is None]


#: the time of the station's inert crew-timeline rows (the schema's latest): never reached
NEVER_S = 30 * 86400.0
#: the crew inputs the station drives through the events' crew slots (sim/events.py): all of them
CREW_SLOTS = tuple(events_mod.CREW_INPUTS)


def crew_slots(scn) -> tuple:
    """The crew inputs the station drives in ``scn``: every one of :data:`CREW_SLOTS`, but the LGC's
    (``events.LGC_CREW_INPUTS``, refused without it) where it does not run."""
    lgc_runs = scn.lgc is not None and scn.lgc.enabled
    return tuple(k for k in CREW_SLOTS if lgc_runs or k not in events_mod.LGC_CREW_INPUTS)


def with_crew_slots(scn):
    """The scenario with the crew-input slots the station drives: an inert ``[crew.timeline]``
    row (at :data:`NEVER_S`, the input's default) for each of :func:`crew_slots`, so the event
    table carries the slot and the station sets its value between chunks. The resolved scenario
    (``scenario.toml`` of a station run) keeps the rows: ``lemsim run`` of it builds the same
    tree and flies the same frames."""
    data = scn.model_dump(mode="json", exclude_none=True)
    rows = data.setdefault("crew", {}).setdefault("timeline", [])
    have = {(r["input"], r["t_s"]) for r in rows}
    for k in crew_slots(scn):
        if (k, NEVER_S) not in have:
            rows.append({"t_s": NEVER_S, "input": k, "value": events_mod.CREW_INPUTS[k][1]})
    return scenario_mod.parse(data, source=f"{scn.name} (station)")


def leaf_values(values: dict) -> dict:
    """``{slot: float}``: a malfunction's ``{path: value}`` with array values split into their
    elements (``path[i]``), as an event row sets them."""
    out = {}
    for path, v in values.items():
        a = np.asarray(v, float)
        out.update({path: float(a)} if a.ndim == 0 else {f"{path}[{i}]": float(x) for i, x in enumerate(a)})
    return out


def telemetry_packer(first: dict):
    """(pack, unpack) for a chunk's telemetry dict: ``pack`` (jitted) stacks the channels into
    one array per dtype on the device, so the host fetches a chunk's record in one transfer
    instead of one per channel; ``unpack`` turns the fetched arrays back into the dict."""
    groups: dict[str, list[str]] = {}
    for k in sorted(first):
        groups.setdefault(str(np.asarray(first[k]).dtype), []).append(k)
    order = sorted(groups)

    @jax.jit
    def pack(tel):
        return tuple(jnp.stack([tel[k] for k in groups[d]]) for d in order)

    def unpack(arrays) -> dict:
        out = {}
        for d, a in zip(order, arrays):
            out.update(zip(groups[d], np.asarray(a)))
        return out

    return pack, unpack


@dataclasses.dataclass
class CrewControls:
    """The crew's controls as the pages show them (their values in force are the crew slots)."""

    throttle_manual: bool = False
    throttle: float = 0.0
    aca: tuple = (0.0, 0.0, 0.0)
    ttca: tuple = (0.0, 0.0, 0.0)
    attitude_hold: bool = False
    abort: bool = False
    abort_stage: bool = False
    engine_stop: bool = False
    stage: bool = False


def set_slots(params, state, values: dict):
    """``state`` with the switches' slot values set (``{slot name: value}``)."""
    table = params.events
    v = state.switches.values
    for name, x in values.items():
        v = v.at[table.slots.index(name)].set(jnp.asarray(x, jnp.float64))
    return dataclasses.replace(state, switches=dataclasses.replace(state.switches, values=v))


def apply_crew(params, state, crew: dict):
    """``state`` with crew inputs applied as a crew-timeline row applies them
    (``{input: value}``, :data:`lemsim.sim.events.CREW_INPUTS`): a ``set`` input takes the value,
    an ``add`` input (clicks) adds it to the count the LGC has not read yet."""
    table = params.events
    v = state.switches.values
    for name, x in crew.items():
        k = table.slots.index("crew." + name)
        x = jnp.asarray(x, jnp.float64)
        v = v.at[k].set(v[k] + x if events_mod.CREW_INPUTS[name][0] == "add" else x)
    return dataclasses.replace(state, switches=dataclasses.replace(state.switches, values=v))


@dataclasses.dataclass
class Armed:
    id: int
    action: str
    name: str
    channel: str
    op: str
    value: float

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass
class Snapshot:
    name: str
    scenario: str
    params: Any
    state: Any
    controls: CrewControls
    active: tuple
    armed: list
    sim_time_s: float
    wall_utc: str
    file: str | None = None         # the .lemsnap written (sim/snapshot.py), with an output folder


class Segment:
    """One recorded stretch: telemetry.parquet, scenario.toml, inputs.jsonl, summary.json."""

    def __init__(self, folder: Path, scn, frames_per_chunk: int, start: str, frame: int,
                 snapshot: str | None = None):
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "scenario.toml").write_text(scenario_toml(scn))
        meta = run_metadata(scn)
        meta["lemsim.station"] = "1"
        self.recorder = ParquetRecorder(folder / "telemetry.parquet", metadata=meta, keep=True)
        self.log = open(folder / "inputs.jsonl", "w", encoding="utf-8")
        self.write({"header": {"scenario": scn.name, "frames_per_chunk": frames_per_chunk, "start": start,
                               "start_frame": frame, "snapshot": snapshot}})
        self.pending: list[dict] = []
        # the engine thread moves pending records into the recorder while the server's threads
        # read both (``Engine.history``): the move and the read each hold the lock
        self.lock = threading.Lock()

    def write(self, obj: dict) -> None:
        self.log.write(json.dumps(obj) + "\n")
        self.log.flush()

    def record(self, rec: dict, flush: bool = False) -> None:
        self.pending.append(rec)
        if flush or len(self.pending) >= 60:
            self.flush()

    def flush(self) -> None:
        with self.lock:
            if self.pending:
                self.recorder({k: np.concatenate([np.atleast_1d(r[k]) for r in self.pending]) for k in self.pending[0]})
                self.pending = []

    def records(self) -> list[dict]:
        """The segment's records so far (recorded, then pending), each once."""
        with self.lock:
            return list(self.recorder._kept) + list(self.pending)

    def close(self, reason: str, params, state, scn) -> None:
        self.flush()
        self.recorder.close()
        self.log.close()
        tel = self.recorder.kept()
        if tel:
            try:
                from lemsim.analysis.report import write_summary
                from lemsim.analysis.summary import summarize

                write_summary(summarize(scn.name, scn.epoch_utc, reason, tel, params, state),
                              self.folder / "summary.json")
            except Exception as exc:  # noqa: BLE001 - a summary must not lose the telemetry
                (self.folder / "summary-error.txt").write_text(repr(exc))


class Engine:
    """The simulation thread and everything clients may ask of it (see the module doc)."""

    def __init__(self, scenario="descent", out_dir: str | Path | None = "runs/station",
                 display_rate_hz: float = 10.0, rate: str = "1", max_lag_s: float = 0.25):
        if rate not in RATES:
            raise ValueError(f"rate must be one of {sorted(RATES)}")
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.display_rate_hz = display_rate_hz
        self.rate = rate
        self.max_lag_s = max_lag_s
        self.mode = "init"
        self.ready = threading.Event()
        self.load_error: str | None = None
        self._q: queue.Queue = queue.Queue(maxsize=256)
        self._thread: threading.Thread | None = None
        self.events: collections.deque = collections.deque(maxlen=500)
        self._event_seq = 0
        self.snapshots: collections.OrderedDict[str, Snapshot] = collections.OrderedDict()
        self.latest: dict | None = None          # {"seq", "frame", "time_s", "values"}: one record
        self._seq = 0
        self.frame_ms: collections.deque = collections.deque(maxlen=STATS_WINDOW)
        self.late_ms: collections.deque = collections.deque(maxlen=STATS_WINDOW)
        self.late_chunks = 0
        self.resyncs = 0
        self.chunks = 0
        self.segment: Segment | None = None
        self._last_segment: Segment | None = None      # the one just closed (for history)
        self.segments: list[str] = []
        self._segment_count = 0
        self._pending_log: list[dict] = []
        self._load(scenario)

    # ----- set-up ---------------------------------------------------------------------------

    def _load(self, name) -> None:
        """Load a built-in scenario by name, or (from Python) a validated ``Scenario``."""
        if isinstance(name, scenario_mod.Scenario):
            scn, name = name, name.name
        elif name not in scenario_mod.builtin_names():
            raise CommandError(f"no built-in scenario {name!r}")
        else:
            scn = scenario_mod.load(name)
        if scn.alignment is not None:
            raise CommandError(f"scenario {name!r} is an alignment procedure (batch only)")
        self.scn = with_crew_slots(scn)
        built = scenario_mod.build(self.scn)
        built = dataclasses.replace(built, params=strong_types(built.params), state=strong_types(built.state))
        self.built = built
        self.nominal = built.params
        self.params, self.state = built.params, built.state
        self.dt_s = float(built.params.dt_s)
        self.frames_per_record = built.config.frames_per_record
        # one frame per call: every command, crew input and armed condition acts at its frame
        self.frames_per_chunk = 1
        self.chunk_s = self.frames_per_chunk * self.dt_s
        self.fn = chunk_function(self.frames_per_chunk, 1)
        self.controls = CrewControls()
        self.inputs = Inputs.none()          # every crew input is a crew slot, as in a scripted run
        self.catalogue = {m.name: m for m in catalogue(built.params)}
        self.active: dict[str, None] = {}      # the inserted malfunctions, in the order they were inserted
        self.armed: list[Armed] = []
        self._armed_id = 0
        self._next_start = "reset"
        # compile before the clock starts (the same executables the loop calls)
        t0 = time.perf_counter()
        jax.block_until_ready(self.fn(self.params, self.state, self.inputs))
        first = jax.device_get(initial_telemetry(self.params, self.state))
        self.channel_names = sorted(first)
        self._pack, self._unpack = telemetry_packer(first)
        jax.block_until_ready(self._pack(self.fn(self.params, self.state, self.inputs)[1]))
        self.compile_s = time.perf_counter() - t0
        self._publish({k: np.asarray(v) for k, v in first.items()})
        self.mode = "init"
        self.log_event("load", f"scenario {name} ready (compiled in {self.compile_s:.1f} s; chunk "
                               f"{self.frames_per_chunk} frames = {self.chunk_s:.3f} s)")

    # ----- the thread -----------------------------------------------------------------------

    def start(self) -> "Engine":
        self._thread = threading.Thread(target=self._loop, name="lemsim-engine", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        if self._thread is None:
            self._shutdown()
            return
        try:
            self.submit(self._shutdown).result(timeout)
        except Exception:  # noqa: BLE001 - the thread may be gone already
            pass
        self._thread.join(timeout)

    def submit(self, fn: Callable, *args) -> concurrent.futures.Future:
        """Queue ``fn(*args)`` for the engine thread (the next chunk boundary)."""
        fut: concurrent.futures.Future = concurrent.futures.Future()
        if self.mode == "shutdown":
            fut.set_exception(CommandError("the station is shut down"))
            return fut
        try:
            self._q.put_nowait((fn, args, fut))
        except queue.Full:
            fut.set_exception(CommandError("too many commands queued; try again"))
        return fut

    def call(self, name: str, *args, timeout: float = 120.0):
        """Run the command ``name`` on the engine thread and wait for its result."""
        return self.submit(getattr(self, "cmd_" + name), *args).result(timeout)

    def _apply_commands(self, block_s: float = 0.0) -> None:
        deadline = time.perf_counter() + block_s
        while True:
            wait = deadline - time.perf_counter()
            try:
                fn, args, fut = self._q.get(timeout=wait) if wait > 0 else self._q.get_nowait()
            except queue.Empty:
                return
            if fut.set_running_or_notify_cancel():
                try:
                    fut.set_result(fn(*args))
                except Exception as exc:  # noqa: BLE001 - goes back to the client
                    fut.set_exception(exc)
            if self.mode == "shutdown" or block_s > 0:
                return     # a command while waiting: let the loop look at the mode again

    def _loop(self) -> None:
        self.ready.set()
        anchor_wall = anchor_sim = None
        while self.mode != "shutdown":
            if self.mode != "run":
                anchor_wall = None
                self._apply_commands(block_s=0.05)
                continue
            self._apply_commands()
            if self.mode != "run":
                continue
            rate = RATES[self.rate]
            if anchor_wall is None or rate != getattr(self, "_anchor_rate", None):
                anchor_wall, anchor_sim, self._anchor_rate = time.perf_counter(), self.flown_time_s, rate
            self._chunk()
            if self.mode != "run" or math.isinf(rate):
                continue
            due = anchor_wall + (self.flown_time_s - anchor_sim) / rate
            now = time.perf_counter()
            late = now - due
            self.late_ms.append(max(late, 0.0) * 1e3)
            if late > self.chunk_s / rate:
                self.late_chunks += 1
            if late > self.max_lag_s:
                self.resyncs += 1
                anchor_wall, anchor_sim = now, self.flown_time_s
            while self.mode == "run" and (left := due - time.perf_counter()) > 0:
                self._apply_commands(block_s=left)
                if RATES[self.rate] != rate:
                    break
        self._close_segment("shutdown")

    @property
    def flown_time_s(self) -> float:
        """Simulated time flown: base frames × dt. The clock pacing follows, and the one that
        ``run.duration_s`` counts (a mission's skipped surface stay is not flown)."""
        return self._frame * self.dt_s

    @property
    def sim_time_s(self) -> float:
        """The simulation clock (telemetry ``time_s``): flown time plus the time skipped so far
        (``sim/mission.py``: ``frame · dt + time_offset_s``)."""
        return self.flown_time_s + self._offset_s

    @property
    def state(self):
        return self._state

    @state.setter
    def state(self, s) -> None:
        self._state = s
        self._frame = int(s.frame)
        self._offset_s = 0.0 if s.mission is None else float(s.mission.time_offset_s)

    def _chunk(self) -> None:
        if self.segment is None and self.out_dir is not None:
            self._open_segment(self._next_start)
        for entry in self._pending_log:
            if self.segment is not None:
                self.segment.write(entry)
        self._pending_log = []
        t0 = time.perf_counter()
        state, tel = self.fn(self.params, self.state, self.inputs)
        packed = jax.device_get(self._pack(tel))                 # one transfer per chunk
        rec = self._unpack(packed)
        self.frame_ms.append((time.perf_counter() - t0) * 1e3 / self.frames_per_chunk)
        self.chunks += 1
        if not all(np.isfinite(a).all() for a in packed):
            bad = [k for k, v in rec.items() if not np.all(np.isfinite(v))]
            self.mode = "freeze"
            self.log_event("non-finite", f"non-finite telemetry at t = {self.sim_time_s:.2f} s in "
                                         f"{', '.join(bad[:4])}; frozen before the chunk")
            return
        was_landed = bool(self.latest["values"]["true.landed"] > 0.5)
        self._state = state                                         # no sync: the frame is in the record
        self._frame = frame = int(rec["frame"][-1])
        offset, skipped = float(rec["time_s"][-1]) - frame * self.dt_s, self._offset_s
        self._offset_s = offset
        if offset - skipped > 0.5 * self.dt_s:                      # a mission's surface stay skipped
            self.log_event("time skip", f"surface stay skipped: the clock moved on by {offset - skipped:,.0f} s "
                                        f"to t = {self.sim_time_s:,.2f} s")
        if self.segment is not None and frame % self.frames_per_record == 0:
            self.segment.record(rec)
        self._publish(rec)
        self._check_armed(rec)
        if not was_landed and rec["true.landed"][0] > 0.5:
            td = self.touchdown()
            self.log_event("touchdown", "touchdown: " + ", ".join(f"{k} {v:.2f}" for k, v in td.items()))
            if self.built.config.stop_on_touchdown:          # a mission flies on after the landing
                self.mode = "freeze"
                self._end_segment("touchdown")
        elif self.flown_time_s >= self.scn.run.duration_s - 1e-9:
            self.log_event("end", f"end time {self.scn.run.duration_s:g} s reached; frozen")
            self.mode = "freeze"
            self._end_segment("end time")

    def _publish(self, rec: dict) -> None:
        self._last_record = rec
        self._seq += 1
        vals = {k: np.asarray(v).reshape(-1)[-1].item() for k, v in rec.items()}
        self.latest = {"seq": self._seq, "frame": int(vals["frame"]), "time_s": vals["time_s"], "values": vals}

    # ----- segments and the input log ---------------------------------------------------------

    def _open_segment(self, start: str) -> None:
        self._segment_count += 1
        stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        folder = self.out_dir / f"{self.scn.name}-{stamp}-{self._segment_count}"
        self.segment = Segment(folder, self.scn, self.frames_per_chunk, start, self._frame,
                               snapshot=getattr(self, "_restored_file", None) if start == "restore" else None)
        self.segments.append(str(folder))
        # the record at the segment's start (a batch run's t = 0 record when it starts at a reset)
        first = jax.device_get(initial_telemetry(self.params, self.state))
        self.segment.record({k: np.atleast_1d(np.asarray(v)) for k, v in first.items()})
        # what differs from the nominal at the start (a restore): parameters and crew inputs
        diff = {p: v for p, v in self._param_diff().items()}
        if diff:
            self.segment.write({"frame": self._frame, "params": diff})
        self.log_event("record", f"recording to {folder}")

    def _end_segment(self, reason: str) -> None:
        """The run ended as a batch run would (touchdown, end time): finish its folder; running
        on starts a new one (which, not starting at a reset, does not replay on its own)."""
        if self.segment is not None:
            self._close_segment(reason)
            self._next_start = "continue"

    def history(self, channels: list[str], span_s: float) -> dict:
        """The recorded records (the scenario's record rate) of the present segment within the
        last ``span_s`` of simulated time: {channel: list} with ``time_s``."""
        seg = self.segment or self._last_segment
        if seg is None:
            return {c: [] for c in ["time_s", *channels]}
        recs = seg.records()
        if not recs:
            return {c: [] for c in ["time_s", *channels]}
        t = np.concatenate([np.atleast_1d(r["time_s"]) for r in recs])
        keep = t >= t[-1] - span_s
        out = {"time_s": t[keep].tolist()}
        for c in channels:
            v = np.concatenate([np.atleast_1d(r[c]) for r in recs])[keep]
            out[c] = [float(x) if np.isfinite(x) else None for x in v]
        return out

    def _param_diff(self) -> dict:
        out = {}
        for m in self.catalogue.values():
            for path in m.values:
                now = np.asarray(get_leaf(self.params, path))
                if not np.array_equal(now, np.asarray(get_leaf(self.nominal, path))):
                    out[path] = now.tolist()
        return out

    def _close_segment(self, reason: str) -> None:
        if self.segment is not None:
            for entry in self._pending_log:
                self.segment.write(entry)
            self._pending_log = []
            self.segment.close(reason, self.params, self.state, self.scn)
            self._last_segment, self.segment = self.segment, None

    def _log_action(self, entry: dict) -> None:
        """An action applied at this chunk boundary, for ``inputs.jsonl`` (written before the
        next chunk runs, so its frame is the frame it first acts in)."""
        offset = float(self._offset_s)          # a mission's skipped surface stay (sim/mission.py)
        self._pending_log.append({"frame": self._frame, **({"offset_s": offset} if offset else {}), **entry})

    def log_event(self, kind: str, text: str) -> None:
        self._event_seq += 1
        self.events.append({"seq": self._event_seq, "kind": kind, "sim_time_s": round(self.sim_time_s, 3)
                            if hasattr(self, "state") else 0.0, "wall_utc": time.strftime("%H:%M:%S", time.gmtime()),
                            "text": text})

    # ----- actions on params, inputs and state ------------------------------------------------

    def _set_params(self, values: dict, label: str) -> None:
        """Set parameter values between chunks. A path the scenario's events drive is a slot:
        its value in force lives in the state's switches, so it is set there (the step writes
        the slots over the params in every frame)."""
        slots = set(self.params.events.slots if self.params.events is not None else ())
        # element by element: a leaf of which only some elements are slots has those set as slots
        flat = leaf_values(values)
        if not any(k in slots for k in flat):
            plain, slotted = values, {}
        else:
            plain = {k: v for k, v in flat.items() if k not in slots}
            slotted = {k: v for k, v in flat.items() if k in slots}
        if plain:
            p = self.params
            for path, v in plain.items():
                p = set_leaf(p, path, v)
            self.params = p
            self._log_action({"params": {k: np.asarray(v, float).tolist() for k, v in plain.items()}, "label": label})
        if slotted:
            self._set_slots(slotted, label)

    def _set_slots(self, values: dict, label: str) -> None:
        """Set slot values in force (``SimState.switches.values``) between chunks."""
        self.state = set_slots(self.params, self.state, values)
        self._log_action({"slots": values, "label": label})

    def slot(self, name: str) -> float:
        sw = self.state.switches
        return float(sw.values[self.params.events.slots.index(name)])

    def _set_state(self, values: dict, label: str) -> None:
        s = self.state
        for path, v in values.items():
            s = replace_path(s, path, v)
        self.state = s
        self._log_action({"state": values, "label": label})

    def _apply_crew(self, crew: dict) -> None:
        """Crew inputs between chunks, as a crew-timeline row at this frame applies them."""
        self.state = apply_crew(self.params, self.state, crew)
        self._log_action({"crew": crew})

    # ----- commands (run on the engine thread) ------------------------------------------------

    def cmd_run(self, rate: str | None = None) -> dict:
        if rate is not None:
            self.cmd_rate(rate)
        if self.flown_time_s >= self.scn.run.duration_s - 1e-9:
            raise CommandError("the scenario's end time is reached; reset or restore first")
        if self.mode != "run":
            self.mode = "run"
            self.log_event("run", f"run at ×{self.rate}")
        return self.status()

    def cmd_freeze(self) -> dict:
        if self.mode == "run":
            self.mode = "freeze"
            self.log_event("freeze", f"frozen at t = {self.sim_time_s:.2f} s")
        return self.status()

    def cmd_rate(self, rate: str) -> dict:
        if rate not in RATES:
            raise CommandError(f"rate must be one of {sorted(RATES)}")
        if rate != self.rate:
            self.rate = rate
            self.log_event("rate", f"time acceleration ×{rate}")
        return self.status()

    def cmd_reset(self, scenario: str | None = None) -> dict:
        name = scenario or self.scn.name
        if name != self.scn.name and name not in station_scenarios():
            raise CommandError(f"no station scenario {name!r}; choose one of {station_scenarios()}")
        self._close_segment("reset")
        self._last_segment = None
        self.mode = "init"
        if name == self.scn.name:
            self.params, self.state = self.built.params, self.built.state
            self.controls = CrewControls()
            self.active, self.armed = {}, []
            self._pending_log = []
            self._next_start = "reset"
            self._publish(jax.device_get(initial_telemetry(self.params, self.state)))
            self.log_event("reset", f"reset to the start of {name}")
        else:
            self._load(name)
            self.snapshots.clear()
        return self.status()

    def cmd_snapshot(self, name: str | None = None) -> dict:
        name = name or f"snap-{self.sim_time_s:.1f}s"
        if name not in self.snapshots and len(self.snapshots) >= MAX_SNAPSHOTS:
            self.snapshots.popitem(last=False)
        self.snapshots[name] = Snapshot(name=name, scenario=self.scn.name, params=self.params, state=self.state,
                                        controls=dataclasses.replace(self.controls), active=tuple(self.active),
                                        armed=[dataclasses.replace(a) for a in self.armed],
                                        sim_time_s=self.sim_time_s, wall_utc=time.strftime("%H:%M:%S", time.gmtime()))
        if self.out_dir is not None:
            from lemsim.sim import snapshot as snapshot_mod

            safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)
            if safe != name:                      # "a b" and "a_b" each get their own file
                safe += f"-{zlib.crc32(name.encode()):08x}"
            path = self.out_dir / "snapshots" / f"{self.scn.name}-{safe}.lemsnap"
            rec = {k: np.asarray(v).reshape(-1)[-1] for k, v in self._last_record.items()}
            snapshot_mod.save(path, self.scn.name, scenario_toml(self.scn), self.params, self.state, rec,
                              self._frame // self.frames_per_record, self.sim_time_s)
            self.snapshots[name].file = str(path)
        self.log_event("snapshot", f"snapshot {name} at t = {self.sim_time_s:.2f} s")
        return {"name": name, "sim_time_s": self.sim_time_s, "file": self.snapshots[name].file}

    def snapshot_list(self) -> list[dict]:
        return [{"name": s.name, "sim_time_s": s.sim_time_s, "wall_utc": s.wall_utc, "scenario": s.scenario,
                 "file": s.file} for s in list(self.snapshots.values())]   # (a copy: the engine may add one)

    def cmd_restore(self, name: str) -> dict:
        snap = self.snapshots.get(name)
        if snap is None:
            raise CommandError(f"no snapshot {name!r}")
        self._close_segment("restore")
        self._last_segment = None
        self.params, self.state = snap.params, snap.state
        self.controls = dataclasses.replace(snap.controls)
        self.active, self.armed = dict.fromkeys(snap.active), [dataclasses.replace(a) for a in snap.armed]
        self._pending_log = []
        self._next_start = "restore"
        self._restored_file = snap.file
        self.mode = "freeze"
        self._publish(jax.device_get(initial_telemetry(self.params, self.state)))
        self.log_event("restore", f"restored {name} (t = {snap.sim_time_s:.2f} s); frozen")
        return self.status()

    def cmd_malfunction(self, action: str, name: str, when: dict | None = None) -> dict:
        """Insert or remove a catalogue malfunction now (from the next frame), or arm it on
        ``when`` (``channel op value``): it then acts from the frame after the first whose
        telemetry record meets the condition (the scenario events' rule)."""
        m = self.catalogue.get(name)
        if m is None:
            raise CommandError(f"no malfunction {name!r} in this scenario's catalogue")
        if when is None:
            self._apply_malfunction(action, m)
            return {"active": sorted(self.active)}
        if when["channel"] not in self.channel_names:
            raise CommandError(f"no channel {when['channel']!r}")
        if len(self.armed) >= MAX_ARMED:
            raise CommandError(f"at most {MAX_ARMED} armed malfunctions")
        self._armed_id += 1
        a = Armed(self._armed_id, action, name, when["channel"], when["op"], float(when["value"]))
        self.armed.append(a)
        self.log_event("arm", f"armed: {action} {name} when {a.channel} {a.op} {a.value:g}")
        self._check_armed(self._last_record)      # it may hold already: then from the next frame
        return {"armed": a.to_json()}

    def _apply_malfunction(self, action: str, m: Malfunction) -> None:
        if action == "insert":
            self._set_params(m.values, f"insert {m.name}")
            self.active.pop(m.name, None)
            self.active[m.name] = None
        else:
            self.active.pop(m.name, None)
            self._set_params(malf_registry.removed_values(m.name, self.nominal, list(self.active)), f"remove {m.name}")
        self.log_event("malfunction", f"{action} {m.name} at t = {self.sim_time_s:.2f} s")

    def _check_armed(self, rec: dict) -> None:
        """Apply the armed malfunctions whose condition the record (the state at the present
        frame's start) meets: they act from this frame on."""
        if not self.armed:
            return
        keep = []
        for a in self.armed:
            v = float(np.asarray(rec[a.channel]).reshape(-1)[-1])
            if _OPS[a.op](v, a.value):
                self.log_event("trigger", f"{a.channel} = {v:g} {a.op} {a.value:g} (frame {self._frame})")
                self._apply_malfunction(a.action, self.catalogue[a.name])
            else:
                keep.append(a)
        self.armed = keep

    def cmd_crew(self, msg: dict) -> dict:
        """The crew's controls, every one through its crew slot (``crew.*``, the inputs a
        scripted ``[crew] timeline`` drives; :func:`apply_crew`). The attitude controller's
        deflection d is ``crew.aca_rate_*_degps`` = d × ACA_FULL_RATE_DEGPS: with the LGC, out of
        detent it selects PGNS attitude hold (the DAP flies the rate command and holds the
        attitude it has when the stick comes back; AUTO gives the attitude back to the
        guidance); without it the controller fires the jets directly. The rate-of-descent switch,
        the landing-point designator, attitude hold and the aborts are the LGC's inputs: a
        scenario without it refuses them."""
        for key, what in (("rod_click", "the rate-of-descent switch"), ("redesignate", "redesignation"),
                          ("attitude_hold", "attitude hold"), ("abort", "ABORT"), ("abort_stage", "ABORT STAGE")):
            if msg.get(key) is not None:
                self._needs_lgc(what)
        c = dataclasses.replace(self.controls)
        crew: dict[str, float] = {}
        if msg.get("throttle_manual") is not None:
            c.throttle_manual = bool(msg["throttle_manual"])
        if msg.get("throttle") is not None:
            c.throttle = float(msg["throttle"])
        if (c.throttle_manual, c.throttle) != (self.controls.throttle_manual, self.controls.throttle):
            crew.update(throttle_manual=float(c.throttle_manual), throttle=c.throttle)
        if msg.get("aca") is not None and tuple(float(x) for x in msg["aca"]) != self.controls.aca:
            c.aca = tuple(float(x) for x in msg["aca"])
            crew.update({f"aca_rate_{a}_degps": ACA_FULL_RATE_DEGPS * x for a, x in zip("xyz", c.aca)})
            if self.params.lgc is not None and any(x != 0.0 for x in c.aca) and not c.attitude_hold:
                c.attitude_hold = True
                crew["attitude_hold"] = 1.0
        if msg.get("attitude_hold") is not None:
            c.attitude_hold = bool(msg["attitude_hold"])
            crew["attitude_hold"] = float(c.attitude_hold)
        if msg.get("ttca") is not None and tuple(float(x) for x in msg["ttca"]) != self.controls.ttca:
            c.ttca = tuple(float(x) for x in msg["ttca"])
            crew.update({f"ttca_{a}": x for a, x in zip("xyz", c.ttca)})
        for key, text in (("abort", "ABORT: the LGC flies ascent guidance on the DPS"),
                          ("abort_stage", "ABORT STAGE: the LGC stages and flies ascent guidance on the APS"),
                          ("engine_stop", "ENGINE STOP"), ("stage", "STAGE")):
            if msg.get(key) is not None and bool(msg[key]) != getattr(c, key):
                setattr(c, key, bool(msg[key]))
                crew[key] = float(getattr(c, key))
                self.log_event("crew", text if getattr(c, key) else f"{key.upper().replace('_', ' ')} released")
        if msg.get("rod_click") is not None:
            click = int(msg["rod_click"])
            crew.update(rod_mode=1.0, rod_clicks=float(click))
            self.log_event("crew", f"ROD click {click:+d}")
        if msg.get("redesignate") is not None:
            crew["lpd_clicks"] = 1.0 if msg["redesignate"] == "long" else -1.0
            self.log_event("crew", f"LPD click {msg['redesignate']}")
        self.controls = c
        if crew:
            self._apply_crew(crew)
        return {"ok": True, "crew": crew}

    def _needs_lgc(self, what: str) -> None:
        if self.params.crew is None or self.params.lgc is None:
            raise CommandError(f"{what} needs a scenario with the LGC")

    def _shutdown(self) -> dict:
        self.mode = "shutdown"
        return {"mode": "shutdown"}

    # ----- read-only views (any thread) -------------------------------------------------------

    def touchdown(self) -> dict:
        td = self.state.touchdown
        return {"time_s": float(td.time_s), "vertical_speed_mps": float(td.vertical_speed_mps),
                "horizontal_speed_mps": float(td.horizontal_speed_mps), "tilt_deg": float(np.degrees(td.tilt_rad))}

    def status(self) -> dict:
        # read from the server's threads while the engine thread runs: each shared attribute once
        seg = self.segment
        ft = np.asarray(list(self.frame_ms), dtype=float)
        lt = np.asarray(list(self.late_ms), dtype=float)
        pct = (lambda a, q: float(np.percentile(a, q)) if a.size else None)  # noqa: E731
        landed = bool(self.latest and self.latest["values"].get("true.landed", 0.0) > 0.5)
        return {
            "mode": self.mode, "scenario": self.scn.name, "description": self.scn.description,
            "sim_time_s": self.sim_time_s, "flown_time_s": self.flown_time_s, "frame": self._frame,
            "duration_s": self.scn.run.duration_s,
            "rate": self.rate, "base_rate_hz": self.scn.run.base_rate_hz, "chunk_s": self.chunk_s,
            "frames_per_chunk": self.frames_per_chunk, "chunks": self.chunks,
            "frame_time_p50_ms": pct(ft, 50), "frame_time_p99_ms": pct(ft, 99),
            "frame_time_max_ms": float(ft.max()) if ft.size else None,
            "late_p99_ms": pct(lt, 99), "late_chunks": self.late_chunks, "resyncs": self.resyncs,
            "overrun_policy": f"catch up without sleeping; re-anchor the clock past {self.max_lag_s:g} s of lag",
            "compile_s": self.compile_s, "recording": str(seg.folder) if seg else None,
            "segments": list(self.segments), "active_malfunctions": sorted(list(self.active)),
            "armed": [a.to_json() for a in list(self.armed)], "touchdown": self.touchdown() if landed else None,
            "controls": dataclasses.asdict(self.controls), "has_lgc": self.params.lgc is not None,
        }


def replay(folder: str | Path) -> dict:
    """Run a recorded segment again from its scenario (or, for a segment that starts at a
    restore, from the snapshot file it names) and ``inputs.jsonl``; returns the records at the
    scenario's record rate (what ``telemetry.parquet`` holds)."""
    folder = Path(folder)
    lines = [json.loads(x) for x in (folder / "inputs.jsonl").read_text().splitlines() if x.strip()]
    head = lines[0]["header"]
    if head["start"] == "reset":
        scn = scenario_mod.load(folder / "scenario.toml")    # with the station's crew slots
        built = scenario_mod.build(scn)
    elif head["start"] == "restore" and head.get("snapshot"):
        from lemsim.sim import snapshot as snapshot_mod

        built, _ = snapshot_mod.restore(head["snapshot"])
    else:
        raise ValueError(f"segment {folder} starts at a {head['start']} without a snapshot file: it does not replay")
    built = dataclasses.replace(built, params=strong_types(built.params), state=strong_types(built.state))
    fpc, fpr = head["frames_per_chunk"], built.config.frames_per_record
    fn = chunk_function(fpc, 1)
    p, s = built.params, built.state
    u = Inputs.none()
    actions = collections.defaultdict(list)
    for e in lines[1:]:
        actions[e["frame"]].append(e)
    from lemsim.sim.recorder import read

    n_rows = len(read(folder / "telemetry.parquet")["time_s"])
    out = [jax.device_get(initial_telemetry(p, s))]
    while len(out) < n_rows:
        for e in actions.get(int(s.frame), []):
            for path, v in e.get("params", {}).items():
                p = set_leaf(p, path, v)
            if "slots" in e:
                s = set_slots(p, s, e["slots"])
            if "crew" in e:
                s = apply_crew(p, s, e["crew"])
            for path, v in e.get("state", {}).items():
                s = replace_path(s, path, v)
        s, tel = fn(p, s, u)
        if int(s.frame) % fpr == 0:
            out.append(jax.device_get(tel))
    return {k: np.concatenate([np.atleast_1d(np.asarray(r[k])) for r in out]) for k in out[0]}


def timeline_scenario(folder: str | Path):
    """A recorded segment that starts at a reset as a plain scenario: the run folder's
    ``scenario.toml`` with every crew input of ``inputs.jsonl`` as a ``[crew] timeline`` row and
    every parameter change (a malfunction inserted or removed) as an ``[[events]]`` row ``set``
    at the time of the frame it acted from. ``lemsim run`` of it flies the segment's frames: the
    same telemetry bit for bit, but for ``sim.events_fired``, which counts these rows as they
    fire."""
    folder = Path(folder)
    lines = [json.loads(x) for x in (folder / "inputs.jsonl").read_text().splitlines() if x.strip()]
    head = lines[0]["header"]
    if head["start"] != "reset":
        raise ValueError(f"segment {folder} starts at a {head['start']}, not at a reset: replay() it instead")
    data = scenario_mod.load(folder / "scenario.toml").model_dump(mode="json", exclude_none=True)
    dt_s = 1.0 / data["run"]["base_rate_hz"]       # as scenario.build sets params.dt_s
    timeline = data.setdefault("crew", {}).setdefault("timeline", [])
    events = data.setdefault("events", [])
    for e in lines[1:]:
        # the frame's start time, as the step computes it (frame · dt); after a mission's time skip
        # the clock is frame · dt + offset: half a frame earlier, so that the row fires in that
        # frame whatever the last bit of the step's sum
        offset = e.get("offset_s", 0.0)
        t_s = e["frame"] * dt_s if not offset else (e["frame"] - 0.5) * dt_s + offset
        for name, v in e.get("crew", {}).items():
            timeline.append({"t_s": t_s, "input": name, "value": float(v)})
        values = {**e.get("params", {}), **e.get("slots", {})}
        flat = {}
        for path, v in values.items():
            a = np.asarray(v, float)
            flat.update({path: float(a)} if a.ndim == 0 else {f"{path}[{i}]": float(x) for i, x in enumerate(a)})
        if flat:
            events.append({"at_s": t_s, "set": flat, "label": e.get("label", "station")[:120]})
        if e.get("state"):
            raise ValueError(f"segment {folder}: a state edit at frame {e['frame']} has no scenario form")
    return scenario_mod.parse(data, source=f"{folder} (timeline)")
