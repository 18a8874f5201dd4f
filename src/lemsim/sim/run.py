"""Whole runs: chunked ``lax.scan`` on the device, a Python loop between chunks on the host.

Inside a chunk the frames run as nested loops — outer over telemetry records, inner over the
base frames of one record (``sim.step.advance``: with an LGC, segments from one of its sampling
frames to the next) — so telemetry is computed only when it is kept. Each record carries its
end code (:func:`end_code`: touchdown, DPS propellant exhausted), and a run that has ended
flies no further records (:func:`records_to_end`). Between chunks the host streams the records
to the recorder, advances the progress bar and ends the run: at the first end code, at the end
time, on a stop request (SIGINT/SIGTERM,
see :func:`stop_on_signals`: the run ends after the chunk in progress with reason
``"interrupted"``), and non-finite telemetry — the last re-runs the chunk frame by frame to
name the frame and the first subsystem, in the step's order, that went bad; the records before
the bad one are kept. Chunks are all the same shape, so nothing recompiles after the first; the
frames per record are an argument of the compiled chunk, so another record rate does not
recompile either.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import signal
import threading
from typing import Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np

from lemsim import jitcache
from lemsim.members import member_where, members_axis, per_member
from lemsim.pytree import dotted
from lemsim.sim.state import Inputs, SimParams, SimState
from lemsim.sim.step import advance, step, telemetry
from lemsim.sim.telemetry import channel_map


#: Telemetry groups in the order ``sim.step.step`` computes them within a frame: commands
#: (sequencer, a mission's skip, the radars read at the sampling stage, the LGC with program 3
#: and the DAP), actuators, true motion, IMU/PSA/CDU, CSM, the visual drives. A NaN born in one
#: subsystem reaches the later ones in the same frame; the first bad group in this order is
#: where it was born.
STEP_ORDER = ("seq", "mission", "lr", "rr", "lgc", "rdv", "dap", "dps", "aps", "rcs", "true", "imu", "cdu",
              "pipa", "psa", "csm", "vis", "sim")


class NonFiniteError(RuntimeError):
    """A run produced a NaN or an infinity; names the frame and the first subsystem (in the
    step's order) that went bad. ``state`` is the last state known good (the start of the
    failing chunk), ``telemetry`` the records kept (when the run had no sink)."""

    def __init__(self, frame: int, time_s: float, channels: list[str], state=None, telemetry=None):
        cmap = channel_map()
        group = lambda c: cmap[c].subsystem if c in cmap else c.split(".")[0]  # noqa: E731
        rank = lambda g: STEP_ORDER.index(g) if g in STEP_ORDER else len(STEP_ORDER)  # noqa: E731
        subsystems = sorted({group(c) for c in channels}, key=lambda g: (rank(g), g))
        self.frame, self.time_s, self.channels, self.subsystems = frame, time_s, channels, subsystems
        self.state, self.telemetry = state, telemetry
        first = subsystems[0] if subsystems else "?"
        own = [c for c in channels if group(c) == first]
        shown = ", ".join(own[:4]) + (f" and {len(own) - 4} more" if len(own) > 4 else "")
        later = len(channels) - len(own)
        tail = (f"; {later} channel(s) of {len(subsystems) - 1} later subsystem(s) followed"
                if later else "")
        super().__init__(f"non-finite value at frame {frame} (t = {time_s:.3f} s), first in subsystem "
                         f"{first} ({shown}){tail}")

    @property
    def subsystem(self) -> str:
        return self.subsystems[0] if self.subsystems else "?"


class StopFlag:
    """Set by :func:`stop_on_signals` when SIGINT or SIGTERM arrives; ``flag()`` is true then."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def __call__(self) -> bool:
        return self.signum is not None


@contextlib.contextmanager
def stop_on_signals(signals=(signal.SIGINT, signal.SIGTERM)) -> Iterator[StopFlag]:
    """Within the block, SIGINT/SIGTERM only set the returned flag (the run stops cleanly after
    the chunk in progress); the previous handlers come back at once, so a second signal acts as
    usual. Outside the main thread, where Python cannot take signals, the flag is never set."""
    flag = StopFlag()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    old: dict = {}

    def handler(signum, _frame):
        flag.signum = signum
        for sig, h in old.items():
            signal.signal(sig, h)

    for sig in signals:
        old[sig] = signal.signal(sig, handler)
    try:
        yield flag
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Static shape of a run (changing it recompiles)."""

    frames_per_record: int
    records_per_chunk: int
    duration_s: float               # end time of the run, s from the epoch (a resumed run ends there too)
    stop_on_touchdown: bool = True
    stop_on_propellant_out: bool = True


#: End codes of a record (``end_code``): the run goes on, it touched down, the DPS ran dry while
#: commanded on.
END_NONE, END_TOUCHDOWN, END_PROPELLANT = 0, 1, 2
END_REASONS = {END_TOUCHDOWN: "touchdown", END_PROPELLANT: "DPS propellant out"}
#: ``stops`` that end nothing (a chunk called without end conditions flies every record)
NO_STOPS = np.array([0.0, 0.0, np.inf])


def stops_of(cfg: RunConfig, records_left: float = np.inf) -> np.ndarray:
    """The chunk's ``stops`` argument: (stop at touchdown, stop when the DPS runs dry — 1 or 0 —,
    the records the run has left before its end time): a chunk flies no frame past the
    ``records_left``-th of its records (its later records repeat that one, and its state is the
    state there), so a run whose end time falls inside its last chunk ends at it."""
    return np.array([float(cfg.stop_on_touchdown), float(cfg.stop_on_propellant_out), float(records_left)])


def end_code(tel: dict, was_landed, stops):
    """The end condition a record meets (``END_*``; traced): its touchdown — landed now, not in
    the record before (``was_landed``) — or the DPS dry while commanded on, each where ``stops``
    asks for it. The one rule for every run, batch and pushed-forward run."""
    touchdown = (tel["true.landed"] > 0.5) & ~was_landed & (stops[0] > 0.5)
    dry = (tel["dps.propellant_kg"] <= 0.0) & (tel["dps.throttle_command"] > 0.0) & (stops[1] > 0.5)
    return jnp.where(touchdown, END_TOUCHDOWN, jnp.where(dry, END_PROPELLANT, END_NONE)).astype(jnp.int32)


def records_to_end(advance_record: Callable, observe: Callable, p, s, length: int, stops, ended, members=None):
    """``length`` records by ``lax.scan``: each ``advance_record(p, s, go) -> state`` (no frames
    where ``go`` is false, ``sim.step.advance``), then ``observe(p, state) -> telemetry`` and its
    :func:`end_code`. Once a run has ended (``ended``, or a code in this scan) it flies no more:
    its state holds at its end record's, and its later records repeat that record; so does every
    run after its ``stops[2]``-th record (the end time inside the chunk: no end code). ``members``:
    a batch's (params axes, state axes) (:func:`batch_axes`; ``ended`` one flag per member):
    ``observe`` runs vmapped over the members, and a batch whose members have all ended flies no
    frame; one still flying flies them all and the ended ones keep their held state, but for the
    frame counter, which a batch shares. Returns (state, telemetry of (length,) arrays — a batch:
    (members, length) —, codes)."""
    observe_ = observe if members is None else per_member(observe, members, 0)

    def one(c, _):
        st, done, i = c
        done = done | (i >= stops[2])            # past the run's end time: no more frames
        st1 = advance_record(p, st, ~done if members is None else jnp.any(~done))
        if members is not None:  # a single run that has ended flew no frame: nothing to hold
            held = member_where(done, dataclasses.replace(st, frame=None), dataclasses.replace(st1, frame=None))
            # the frame counter is the batch's clock (one for all members): it runs on
            st1 = dataclasses.replace(held, frame=st1.frame)
        tel = observe_(p, st1)
        code = jnp.where(done, END_NONE, end_code(tel, st.landed > 0.5, stops))
        return (st1, done | (code > END_NONE), i + 1.0), (tel, code)

    (s, _, _), (tel, codes) = jax.lax.scan(one, (s, jnp.asarray(ended, bool), jnp.zeros(())), None, length=length)
    if members is not None:                     # (records, members) -> (members, records)
        tel, codes = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), (tel, codes))
    return s, tel, codes


#: The channels :func:`end_code` reads: a chunk that records only some channels records these too.
END_CHANNELS = ("true.landed", "dps.propellant_kg", "dps.throttle_command")


def recorded_channels(channels: tuple | None) -> Callable:
    """``observe(p, state) -> telemetry``: every channel (``channels`` None), or only ``channels``
    and ``END_CHANNELS`` — XLA then drops the work of the others from the compiled chunk."""
    if channels is None:
        return telemetry
    keep = tuple(dict.fromkeys((*channels, *END_CHANNELS)))

    def observe(p, s):
        tel = telemetry(p, s)
        return {k: tel[k] for k in keep}

    return observe


@functools.lru_cache(maxsize=16)
def _record_chunk(records_per_chunk: int, channels: tuple | None = None) -> Callable:
    """jit(params, state, inputs, frames, stops, ended) -> (state, telemetry of (records,) arrays,
    end codes): a chunk of ``records_per_chunk`` records of ``frames`` base frames each, ended by
    ``stops`` (:func:`records_to_end`), recording ``channels`` (:func:`recorded_channels`). ``frames``
    is an int32 array argument, not a static one, so runs at different record rates (and the
    tests, which use many) share one compiled chunk per record count. ``members``: a batch's axes
    (:func:`batch_axes`; see ``_jitted_batch_chunk``)."""
    observe = recorded_channels(channels)

    def chunk(p, s, u, frames, stops, ended, members=None):
        return records_to_end(lambda p, st, go: advance(p, st, u, frames, go, members), observe, p, s,
                              records_per_chunk, stops, ended, members)

    return chunk


_jitted_chunk = functools.lru_cache(maxsize=16)(
    lambda rpc: jitcache.jit(_record_chunk(rpc), name="lemsim.sim.run.chunk", static=(rpc,)))


class _Chunk:
    """``fn(params, state, inputs) -> (state, telemetry)``: a compiled chunk with its frames per
    record bound, flying every record; :meth:`to_end` ends it as a run's end conditions say."""

    def __init__(self, fn: Callable, frames_per_record: int):
        self._fn = fn
        self.frames = np.int32(frames_per_record)

    def __call__(self, p, s, u):
        return self._fn(p, s, u, self.frames, NO_STOPS, self._none_ended(s))[:2]

    def to_end(self, p, s, u, stops, ended=None):
        """(state, telemetry, end codes (records,)): the runs that meet ``stops`` (``stops_of``)
        fly no further; ``ended`` (a batch: per member) those that already have."""
        return self._fn(p, s, u, self.frames, stops, self._none_ended(s) if ended is None else ended)

    def _none_ended(self, s):
        return np.zeros(np.shape(s.landed), bool)

    def lower(self, p, s, u):
        return _Bound(self._fn.lower(p, s, u, self.frames, NO_STOPS, self._none_ended(s)),
                      (self.frames, NO_STOPS, self._none_ended(s)))

    def start(self, p, s, u) -> Callable[[], None]:
        """Compile (or load) the chunk for these arguments in a background thread; returns the
        waiter (``jitcache.CachedFunction.start``)."""
        return self._fn.start(p, s, u, self.frames, NO_STOPS, self._none_ended(s))


class _Bound:
    """A lowered or compiled chunk with its frames per record (and no end conditions) bound:
    ``compile()`` and calls take (params, state, inputs) as the chunk does, and return (state,
    telemetry); everything else is the wrapped object's."""

    def __init__(self, obj, extra):
        self._obj, self._extra = obj, extra

    def compile(self):
        return _Bound(self._obj.compile(), self._extra)

    def __call__(self, *args):
        return self._obj(*args, *self._extra)[:2]

    def __getattr__(self, name):
        return getattr(self._obj, name)


@functools.lru_cache(maxsize=16)
def chunk_function(frames_per_record: int, records_per_chunk: int) -> Callable:
    """jit(params, state, inputs) -> (state, telemetry dict of (records,) arrays). Compiled once
    per ``records_per_chunk``; the frames per record are an argument (``_record_chunk``)."""
    return _Chunk(_jitted_chunk(records_per_chunk), frames_per_record)


#: Vector parameters a frame uses only element by element (never in a matrix product), so a
#: batch may share them when they are equal across it without changing any rounding. Shared,
#: the IMU's random-walk σ keep the noise ``lax.cond`` (pgns/imu.py ``_noise``) a real branch:
#: a noiseless batch skips the threefry draws instead of running them as a select in every frame.
ELEMENTWISE_VECTORS = frozenset({"imu.gyro.angle_random_walk_rad_per_rts",
                                 "imu.accel.velocity_random_walk_mps_per_rts",
                                 # the DAP's jet tables (autopilot._tables, pair_weights,
                                 # translation_jets): 0/1 selections, products and sums of two
                                 # pairs; shared, a DAP cycle reduces them once for the batch
                                 "lgc.dap.select_uv", "lgc.dap.select_xyz", "lgc.dap.couple_uv",
                                 "lgc.dap.couple_xyz", "lgc.dap.translation_select",
                                 "lgc.dap.jet_failed", "lgc.dap.four_jet",
                                 # the terrain grid: looked up (gathers) and its max/min, never in a
                                 # product; shared, a batch holds one copy, not one a member (a
                                 # 208 x 2,605 profile grid is 4.3 MB)
                                 "terrain.heights_m"})


def _vector_leaf(x) -> bool:
    return len(jax.typeof(x).shape) > 0


def _batched_leaf(path: str, x, batched: frozenset) -> bool:
    """Whether parameter leaf ``x`` at ``path`` carries the batch axis (see ``batch_axes``)."""
    return path in batched or (_vector_leaf(x) and path not in ELEMENTWISE_VECTORS)


def batch_axes(p: SimParams, s: SimState, batched: frozenset):
    """vmap axes of a batch: the parameter leaves named in ``batched`` (dotted paths,
    ``pytree.dotted``), every parameter that is not a scalar, and every state leaf but the frame
    counter carry the batch axis; the other (scalar) parameters are shared. Shared scalars keep
    the branches that depend only on them and on the frame counter (``lax.cond`` on
    ``frame % period``, on a program or law switch) real branches under vmap instead of selects
    that would run, say, the 2-s LGC cycle in every frame. Vectors and matrices are not shared
    (but for ``ELEMENTWISE_VECTORS``): a shared matrix times a batched vector becomes one matrix
    product over the batch, which rounds differently from the runs one by one."""
    pa = jax.tree_util.tree_map_with_path(
        lambda kp, x: 0 if _batched_leaf(dotted(kp), x, batched) else None, p)
    sa = dataclasses.replace(jax.tree_util.tree_map(lambda _: 0, s), frame=None)
    return pa, sa


def _with_batch_axis(p: SimParams, batched: frozenset, n: int) -> SimParams:
    """``p`` with the batch axis given to the shared vectors and matrices (see ``batch_axes``)."""
    return jax.tree_util.tree_map_with_path(
        lambda kp, x: jnp.broadcast_to(x, (n,) + jnp.shape(x))
        if (_batched_leaf(dotted(kp), x, batched) and dotted(kp) not in batched) else x, p)


def _batch_size(s: SimState) -> int:
    return jax.typeof(s.lem.position_m).shape[0]


@functools.lru_cache(maxsize=16)
def _jitted_batch_chunk(records_per_chunk: int, batched: frozenset, channels: tuple | None = None) -> Callable:
    chunk = _record_chunk(records_per_chunk, channels)

    def run_members(p, s, u, frames, stops, ended):
        p = _with_batch_axis(p, batched, _batch_size(s))
        # the loops over the whole batch, each frame's stages and each record's telemetry vmapped
        # over its members (sim.step.advance, records_to_end): the same values as vmap over the
        # single run's chunk, traced without the loops' batching rules
        with members_axis():
            return chunk(p, s, u, frames, stops, ended, batch_axes(p, s, batched))

    # on disk by a key computed without tracing (lemsim.jitcache), as the single run's chunk: a warm
    # ``lemsim montecarlo`` neither traces nor lowers the vmapped loop
    return jitcache.jit(run_members, name="lemsim.sim.run.batch_chunk",
                        static=(records_per_chunk, tuple(sorted(batched)), channels))


@functools.lru_cache(maxsize=16)
def batch_chunk_function(frames_per_record: int, records_per_chunk: int, batched: frozenset,
                         channels: tuple | None = None) -> Callable:
    """jit(params, state, inputs) -> (state, telemetry of (batch, records)): the single-run chunk
    (``chunk_function``) over a batch (``batch_axes``), its loops over the whole batch and each
    frame's stages and record's telemetry vmapped over the members (the values of ``vmap`` over
    the single chunk, bit for bit). ``params`` has the batch axis on
    the leaves ``batched`` names only; ``state`` on every leaf but the shared frame counter.
    ``channels``: record only these (and ``END_CHANNELS``; :func:`recorded_channels`), None: all."""
    return _Chunk(_jitted_batch_chunk(records_per_chunk, batched, channels), frames_per_record)


@functools.lru_cache(maxsize=16)
def batch_initial_telemetry(batched: frozenset) -> Callable:
    """jit(params, state) -> the t = 0 record of every member (arguments as
    ``batch_chunk_function``)."""
    def fn(p, s):
        p = _with_batch_axis(p, batched, _batch_size(s))
        pa, sa = batch_axes(p, s, batched)
        return jax.vmap(telemetry, in_axes=(pa, sa))(p, s)

    return jitcache.jit(fn, name="lemsim.sim.run.batch_initial_telemetry", static=tuple(sorted(batched)))


def split_batch(p_batch: SimParams):
    """(params with every leaf that is equal across the batch taken from member 0, the dotted
    paths of the leaves that differ): a batch given with the batch axis on every parameter leaf,
    as ``batch_chunk_function`` takes it."""
    batched = set()

    def one(kp, x):
        x = np.asarray(x)
        if np.array_equal(x, np.broadcast_to(x[:1], x.shape), equal_nan=True):
            return jnp.asarray(x[0])
        batched.add(dotted(kp))
        return jnp.asarray(x)

    p = jax.tree_util.tree_map_with_path(one, p_batch)
    return p, frozenset(batched)


_single_step_with_telemetry = jax.jit(lambda p, s, u: (lambda s1: (s1, telemetry(p, s1)))(step(p, s, u)))


def locate_non_finite(p: SimParams, s: SimState, u: Inputs, max_frames: int) -> NonFiniteError | None:
    """Re-run up to ``max_frames`` frames one by one from ``s`` and name the first bad channel."""
    for _ in range(max_frames):
        s, tel = _single_step_with_telemetry(p, s, u)
        bad = [k for k, v in tel.items() if not np.all(np.isfinite(np.asarray(v)))]
        if bad:
            return NonFiniteError(int(s.frame), float(tel["time_s"]), bad)
    return None


initial_telemetry = jitcache.jit(telemetry)


def _bad_channels(tel: dict, i: int) -> list[str]:
    return [k for k, v in tel.items() if not np.all(np.isfinite(np.asarray(v)[i]))]


def run(p: SimParams, s: SimState, cfg: RunConfig, *, sink: Callable[[dict], None] | None = None,
        progress: Callable[[float], None] | None = None, inputs: Inputs | None = None,
        stop: Callable[[], bool] | None = None, snapshot_at: tuple[float, ...] = (),
        on_snapshot: Callable | None = None, first_record: dict | None = None):
    """Run to the end conditions. Returns (final state, end reason, telemetry or None).

    ``sink(records)`` receives each chunk's kept records (dict of numpy arrays); without a sink
    the records are concatenated and returned. ``stop()`` is asked between chunks; true ends
    the run with reason ``"interrupted"``. A non-finite record raises ``NonFiniteError`` after
    the records before it have gone to the sink (the t = 0 record is kept even when it is the
    bad one, so the file shows what was wrong).
    """
    u = Inputs.none() if inputs is None else inputs
    fn = chunk_function(cfg.frames_per_record, cfg.records_per_chunk)
    kept: list[dict] = []
    emit = sink if sink is not None else kept.append

    def failed(err: NonFiniteError) -> NonFiniteError:
        if sink is None and kept:
            err.telemetry = {k: np.concatenate([c[k] for c in kept]) for k in kept[0]}
        return err

    # the chunk compiles (cold) or loads beside the t = 0 record's own compile or load
    chunk_ready = fn.start(p, s, u)
    if first_record is None:
        first_record = initial_telemetry(p, s)
    first = {k: np.atleast_1d(np.asarray(v)) for k, v in first_record.items()}
    emit(first)
    bad0 = _bad_channels(first, 0)
    if bad0:
        raise failed(NonFiniteError(int(s.frame), float(first["time_s"][0]), bad0, state=s))
    record_dt = cfg.frames_per_record * float(p.dt_s)
    end_record = int(round(cfg.duration_s / record_dt))
    done_records = int(s.frame) // cfg.frames_per_record      # 0, or a resumed snapshot's record
    snaps = sorted({int(round(t / record_dt)) for t in snapshot_at})
    if on_snapshot is not None and done_records in snaps:
        on_snapshot(s, {k: v[0] for k, v in first.items()}, done_records, done_records * record_dt)
    chunk_ready()
    fn1 = None
    reason = "end time"
    while done_records < end_record:
        stops = stops_of(cfg, end_record - done_records)
        if stop is not None and stop():
            reason = "interrupted"
            break
        s_start = s
        upcoming = [k for k in snaps if k > done_records]
        length = cfg.records_per_chunk
        if on_snapshot is not None and upcoming and upcoming[0] < done_records + length:
            fn1 = fn1 or chunk_function(cfg.frames_per_record, 1)
            s, tel, ends = fn1.to_end(p, s, u, stops)
            length = 1
        else:
            s, tel, ends = fn.to_end(p, s, u, stops)
        tel = {k: np.asarray(v) for k, v in tel.items()}
        n = min(length, end_record - done_records)
        cut = n
        finite = np.ones(length, dtype=bool)
        for v in tel.values():
            finite &= np.isfinite(v)
        if not finite[:n].all():
            k = int(np.argmin(finite[:n]))            # the first bad record
            if k:
                emit({key: v[:k] for key, v in tel.items()})
            err = locate_non_finite(p, s_start, u, cfg.frames_per_record * (k + 1))
            if err is None:
                err = NonFiniteError(int(s_start.frame) + cfg.frames_per_record * (k + 1),
                                     float(tel["time_s"][k]), _bad_channels(tel, k))
            err.state = s_start
            raise failed(err)
        hits = np.nonzero(np.asarray(ends)[:n])[0]
        if hits.size:
            cut = int(hits[0]) + 1
            reason = END_REASONS[int(ends[hits[0]])]
        emit({k: v[:cut] for k, v in tel.items()})
        done_records += cut
        if progress is not None:
            progress(min(done_records * record_dt, cfg.duration_s))
        if hits.size:
            break
        if on_snapshot is not None and done_records in snaps:
            on_snapshot(s, {k: v[cut - 1] for k, v in tel.items()}, done_records, done_records * record_dt)
    telemetry_out = None
    if sink is None:
        telemetry_out = {k: np.concatenate([c[k] for c in kept]) for k in kept[0]}
    return s, reason, telemetry_out


def run_batch(p_batch: SimParams, s_batch: SimState, frames_per_record: int, records: int,
              records_per_chunk: int | None = None):
    """Run a batch (leading axis on every leaf) for a fixed number of records, no early stop.
    Parameter leaves equal across the batch are shared (``split_batch``); the frame counter must
    be the same for every member.

    Returns (final states, telemetry dict of (batch, records) arrays).
    """
    rpc = records if records_per_chunk is None else records_per_chunk
    frame = np.asarray(s_batch.frame)
    if not np.all(frame == frame[0]):
        raise ValueError("run_batch: frame must be the same for every member of a batch")
    n = frame.shape[0]
    p, batched = split_batch(p_batch)
    fn = batch_chunk_function(frames_per_record, rpc, batched)
    u = Inputs.none()
    chunks = []
    s = dataclasses.replace(s_batch, frame=s_batch.frame[0])
    for k in range(-(-records // rpc)):
        s, tel, _ = fn.to_end(p, s, u, np.array([0.0, 0.0, records - k * rpc]))   # none past the last
        chunks.append({k: np.asarray(v) for k, v in tel.items()})
    tel = {k: np.concatenate([c[k] for c in chunks], axis=1)[:, :records] for k in chunks[0]}
    return dataclasses.replace(s, frame=jnp.broadcast_to(s.frame, (n,))), tel
