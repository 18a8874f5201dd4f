"""Monte Carlo: dispersed runs in vmapped batches, locally or on a Dask cluster.

A batch is a set of run indices flown together under ``vmap``; the parameters a dispersion
touches carry the batch axis, every other parameter is shared (unbatched). Chunks of the
scenario's size (``run.chunk_records``) run until every member has ended, each with its own end
reason, judged between chunks exactly as ``sim.run.run`` judges a single run: touchdown (a
``"crash"`` when outside the gear's limits, ``analysis.summary.gear_verdict``), DPS propellant
out, end time, or non-finite (the member's records stop before the bad one; a member that went
non-finite cannot touch the others: under ``vmap`` no value crosses members). The chunk
boundaries, and so every member's final state, are those of the single run, so a member's row
is bit for bit what ``lemsim rerun`` (a single run with the same draws) gives. Without per-run
telemetry a batch records only the channels the rows read (``analysis.summary.SUMMARY_CHANNELS``:
the LEM's and the CSM's position and velocity, mass, propellants, altitude, ...) and the LEM's
attitude and body rate (``RECORDED_CHANNELS``), so it sees a non-finite value when it reaches one
of them: one confined to another channel (an LGC display value, a sheet-J drive) ends
``lemsim rerun``'s run, which records every channel, and not the row — ``lemsim rerun`` then
prints the fields where the two differ.

Run ``i``'s draws are ``fold_in(key(seed), i)`` (``sim.dispersions``): the batch size, the worker
and the order of completion do not change them. ``run_indices`` is one task; ``montecarlo``
splits the runs into contiguous batches and runs them here or as one Dask task each (a task
whose worker dies is run again by the scheduler; results are keyed by run index, so none is
lost or counted twice).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import shutil
import time
import tomllib
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from lemsim.analysis.summary import GEAR_LIMITS, SUMMARY_CHANNELS, end_reason, summarize
from lemsim.pytree import dotted
from lemsim.sim import dispersions as disp
from lemsim.sim.run import END_REASONS, batch_chunk_function, batch_initial_telemetry, chunk_function, stops_of
from lemsim.sim.state import Inputs
from lemsim.sim.step import telemetry
from lemsim.units import FT

#: what a batch without per-run telemetry records: the summary's channels and the rest of the
#: rigid body's state (attitude, body rate), so that a non-finite rigid-body state ends a run at
#: once (as the sensitivity's end check does, ``analysis.sensitivity.end_check_chunk``)
RECORDED_CHANNELS = (*SUMMARY_CHANNELS, *(f"true.attitude_q_{a}" for a in "wxyz"),
                     *(f"true.body_rate_{a}_degps" for a in "xyz"))

#: summary fields left out of a row (the same for every run, or the wall clock)
NOT_IN_ROW = ("scenario", "epoch_utc", "wall_time_s", "real_time_factor", "non_finite", "interrupted_by")

#: default batch: on the CPU per-landing cost still falls at 1,000 but early stopping wastes
#: the slowest member's tail on the rest; a GPU wants thousands of members to fill it
CPU_BATCH, GPU_BATCH = 100, 4096


def default_batch() -> int:
    """The batch size when ``--batch`` is not given: larger when JAX sees a GPU."""
    return GPU_BATCH if jax.default_backend() == "gpu" else CPU_BATCH


_dotted = dotted


#: the chunk vmapped over the dispersed parameters and every state leaf but the frame counter
batch_chunk = batch_chunk_function


def batch_inputs(plan: disp.Plan, indices):
    """(params, state, draws, noise keys, dispersed paths) of a batch: the dispersed params and
    every state leaf (but the frame) with the batch axis."""
    values, keys = plan.draws(indices)
    n = len(indices)
    dispersed = frozenset(leaf for (table, leaf) in values if table == "params")
    pv = {leaf: v for (table, leaf), v in values.items() if table == "params"}
    sv = {leaf: v for (table, leaf), v in values.items() if table == "state"}
    p = jax.tree_util.tree_map_with_path(lambda kp, x: pv.get(_dotted(kp), x), plan.params)

    def state_leaf(kp, x):
        name = _dotted(kp)
        if name == "frame":
            return x
        if name in sv:
            return sv[name]
        if name == "key" and keys is not None:
            return keys
        return jnp.broadcast_to(x, (n,) + jnp.shape(x))

    s = jax.tree_util.tree_map_with_path(state_leaf, plan.state)
    return p, s, values, keys, dispersed


def _touchdown_figures(td, i: int) -> dict:
    """The gear-verdict figures of member ``i``'s touchdown record (for the progress counts)."""
    return {"touchdown_vertical_speed_mps": float(td.vertical_speed_mps[i]),
            "touchdown_horizontal_speed_mps": float(td.horizontal_speed_mps[i]),
            "touchdown_tilt_deg": math.degrees(float(td.tilt_rad[i]))}


def _members(tree, batched: Callable[[str], bool]) -> Callable[[int], object]:
    """``i -> member i of tree``: the leaves whose dotted path ``batched`` names indexed at ``i``,
    the others as they are (the paths are read once per tree, not once per member)."""
    paths, treedef = jax.tree_util.tree_flatten_with_path(tree)
    leaves = [(x, batched(_dotted(kp))) for kp, x in paths]
    return lambda i: jax.tree_util.tree_unflatten(treedef, [x[i] if b else x for x, b in leaves])


@dataclasses.dataclass
class BatchResult:
    rows: list[dict]                    # one per run, in index order
    telemetry: dict                     # index -> {channel: array} at the reduced rate (or empty)
    wall_s: float = 0.0


def row_of(summary: dict, index: int, columns: dict, i: int, run_reason: str) -> dict:
    """A runs.parquet row: the index, the drawn values, every scalar summary figure and the end
    reason with the gear verdict (``analysis.summary.end_reason``)."""
    row: dict = {"index": int(index)}
    for name, col in columns.items():
        row[name] = float(col[i])
    for k, v in summary.items():
        if k in NOT_IN_ROW:
            continue
        if isinstance(v, (list, tuple)):
            v = ",".join(str(x) for x in v)
        elif isinstance(v, (np.floating, np.integer, np.bool_)):
            v = v.item()
        row[k] = v
    row["end_reason"] = end_reason(run_reason, summary)
    return row


def run_indices(built, indices, telemetry_stride: int = 0,
                progress: Callable[[list[str]], None] | None = None, pad_to: int | None = None) -> BatchResult:
    """Fly runs ``indices`` of ``built``'s Monte Carlo as one vmapped batch until every member
    has ended. ``telemetry_stride`` k > 0 keeps every k-th record of each run (0: none, and the
    chunk records only ``RECORDED_CHANNELS``: a run ends "non-finite" at the first record where
    one of them is — the t = 0 record is checked whole, as a single run's);
    ``progress(reasons)`` is called with the end reasons of the members that ended in a chunk.
    ``pad_to``: fly a batch of that size (repeating the last index; the copies are dropped), so
    a last, shorter batch does not compile again."""
    t0 = time.perf_counter()
    plan = disp.plan(built)
    wanted = [int(i) for i in indices]
    indices = wanted + [wanted[-1]] * max(0, (pad_to or 0) - len(wanted))
    n = len(indices)
    p, s, values, keys, dispersed = batch_inputs(plan, indices)
    columns = plan.columns(values)
    cfg = built.config
    fpr, rpc = cfg.frames_per_record, cfg.records_per_chunk
    # without per-run telemetry the chunk records only what the rows read: XLA drops the other
    # channels' work (≈ 5 s of a cold batch's compile, the sheet-J drives most of it)
    fn = batch_chunk(fpr, rpc, dispersed, None if telemetry_stride else RECORDED_CHANNELS)
    u = Inputs.none()
    first = {k: np.asarray(v) for k, v in batch_initial_telemetry(dispersed)(p, s).items()}
    first = {k: (np.broadcast_to(v, (n,)) if v.ndim == 0 else v) for k, v in first.items()}
    record_dt = fpr * float(built.params.dt_s)
    end_record = int(round(cfg.duration_s / record_dt))
    series = {i: {k: [first[k][i:i + 1]] for k in SUMMARY_CHANNELS} for i in range(n)}
    kept_tel: dict = {i: [] for i in range(n)}
    if telemetry_stride:
        for i in range(n):
            kept_tel[i].append({k: v[i:i + 1] for k, v in first.items()})
    reason: dict[int, str] = {}
    final_state: dict = {}
    s0_np = None
    for i in range(n):
        if not all(np.isfinite(first[k][i]) for k in first):
            reason[i] = "non-finite"              # the t = 0 record is kept, as in a single run
            s0_np = jax.device_get(s) if s0_np is None else s0_np
            final_state[i] = s0_np
    mission = built.params.mission is not None          # a whole mission keeps its landing's figures
    done = 0
    while len(reason) < n and done < end_record:
        s_start = s
        ended = np.array([i in reason for i in range(n)])
        s, tel, ends = fn.to_end(p, s, u, stops_of(cfg, end_record - done), ended)
        tel = {k: np.asarray(v) for k, v in tel.items()}
        ends = np.asarray(ends)
        m = min(rpc, end_record - done)
        finite = np.ones((n, rpc), dtype=bool)
        for v in tel.values():
            finite &= np.isfinite(v)
        ended_now = []
        start_np = end_np = None
        for i in range(n):
            if i in reason:
                continue
            cut = m
            why = None
            if not finite[i, :m].all():
                cut = int(np.argmin(finite[i, :m]))   # the records before the first bad one
                why = "non-finite"
            else:
                hits = np.nonzero(ends[i, :m])[0]
                if hits.size:
                    cut = int(hits[0]) + 1
                    why = END_REASONS[int(ends[i, hits[0]])]
                elif done + m >= end_record:
                    why = "end time"
            if cut:
                for k in SUMMARY_CHANNELS:
                    series[i][k].append(tel[k][i, :cut])
                if telemetry_stride:
                    r = np.arange(done + 1, done + 1 + cut)
                    sel = np.nonzero(r % telemetry_stride == 0)[0]
                    if sel.size:
                        kept_tel[i].append({k: v[i, sel] for k, v in tel.items()})
            if why is not None:
                reason[i] = why
                if why == "non-finite":           # the last state known good: the chunk's start
                    start_np = jax.device_get(s_start) if start_np is None else start_np
                    final_state[i] = start_np
                else:                             # held at its end record, as a single run ends
                    end_np = jax.device_get(s) if end_np is None else end_np
                    final_state[i] = end_np
                if i < len(wanted):
                    # the touchdown's figures where the row will have them (summary.summarize)
                    td = _touchdown_figures(final_state[i].touchdown, i) if why == "touchdown" or mission else {}
                    ended_now.append(end_reason(why, td))
        done += m
        if progress is not None and ended_now:
            progress(ended_now)
    # the summaries, member by member (none left flying: the end time ends every one)
    p_member = _members(jax.device_get(p), lambda name: name in dispersed)
    rest = None
    rows = []
    s_members: dict = {}                  # id(state tree) -> its member function (each tree stays referenced)
    for i in range(len(wanted)):
        why = reason.get(i, "end time")
        st = final_state.get(i)
        if st is None:
            rest = jax.device_get(s) if rest is None else rest
            st = rest
        if id(st) not in s_members:
            s_members[id(st)] = _members(st, lambda name: name != "frame")
        tel_i = {k: np.concatenate(series[i][k]) for k in SUMMARY_CHANNELS}   # the run's own records
        summary = summarize(built.scenario.name, built.scenario.epoch_utc, why, tel_i,
                            p_member(i), s_members[id(st)](i))
        rows.append(row_of(summary, indices[i], columns, i, why))
    out_tel = {}
    if telemetry_stride:
        for i in range(len(wanted)):
            parts = kept_tel[i]
            out_tel[indices[i]] = {k: np.concatenate([c[k] for c in parts]) for k in parts[0]}
    return BatchResult(rows=rows, telemetry=out_tel, wall_s=time.perf_counter() - t0)


# --- the single run of one index (lemsim rerun) ---------------------------------------------


def run_overrides(built, index: int):
    """``built`` with run ``index``'s draws set by ``replace_path`` (for ``api.run_scenario``)."""
    plan = disp.plan(built)
    values, keys = plan.draws([index])
    p, s = plan.apply_one(built.params, built.state, values, keys, 0)
    return dataclasses.replace(built, params=p, state=s)


def rerun(mc_dir: str | Path, index: int, out_dir: str | Path | None = None, write_report: bool = True,
          progress: Callable | None = None):
    """Run ``index`` of the Monte Carlo in ``mc_dir`` as a single run with full telemetry and
    report (``OUT/<scenario>-run<index>/``; default OUT: the Monte Carlo folder). Returns the
    ``api.RunResult`` and the run's row as the Monte Carlo writes it."""
    from lemsim.api import run_scenario
    from lemsim.sim.run import NonFiniteError

    mc_dir = Path(mc_dir)
    scenario_path = mc_dir / "scenario.toml"
    if not scenario_path.is_file():
        raise FileNotFoundError(f"{mc_dir} is not a Monte Carlo folder (no scenario.toml)")
    text = scenario_path.read_text()
    built = _built_from_toml(text)
    name = f"{built.scenario.name}-run{int(index)}"
    try:
        result = run_scenario(scenario_path, out_dir=mc_dir if out_dir is None else out_dir,
                              write_report=write_report, overrides=lambda b: run_overrides(b, int(index)),
                              run_name=name, progress=progress)
    except NonFiniteError as exc:
        result = exc.result
    reason = result.summary["end_reason"]
    row = row_of(result.summary, int(index), {k: [v] for k, v in drawn_columns(built, int(index)).items()}, 0,
                 reason)
    return result, row


def drawn_columns(built, index: int) -> dict:
    plan = disp.plan(built)
    values, _ = plan.draws([index])
    return {k: float(v[0]) for k, v in plan.columns(values).items()}


def _same(a, b) -> bool:
    if isinstance(a, (float, int, np.floating, np.integer)) and not isinstance(a, bool) and \
            isinstance(b, (float, int, np.floating, np.integer)) and not isinstance(b, bool):
        return float(a) == float(b) or (math.isnan(float(a)) and math.isnan(float(b)))
    return a == b


def row_differences(row: dict, recorded: dict) -> list[str]:
    """Fields where a rerun's row and the recorded one differ (a figure absent from a run is
    null/NaN in runs.parquet: equal to absent)."""
    out = []
    for k in set(row) | set(recorded):
        a, b = row.get(k), recorded.get(k)
        if a is None and (b is None or (isinstance(b, float) and math.isnan(b))):
            continue
        if b is None and isinstance(a, float) and math.isnan(a):
            continue
        if not _same(a, b):
            out.append(k)
    return sorted(out)


def rows_equal(row: dict, recorded: dict) -> bool:
    return not row_differences(row, recorded)


# --- tasks: one batch each, here or on a Dask worker ----------------------------------------


@functools.lru_cache(maxsize=4)
def _built_from_toml(text: str):
    from lemsim.sim import scenario as scenario_mod

    return scenario_mod.build(scenario_mod.parse(tomllib.loads(text), "montecarlo scenario.toml"))


def batch_task(scenario_text: str, indices: tuple, telemetry_stride: int = 0, pad_to: int | None = None) -> BatchResult:
    """One batch from the resolved scenario TOML (what a Dask worker runs; the built scenario
    is cached per process)."""
    import lemsim  # noqa: F401  (float64 on a fresh worker)

    return run_indices(_built_from_toml(scenario_text), indices, telemetry_stride, pad_to=pad_to)


def batches(runs: int, batch: int) -> list[tuple]:
    """Contiguous index batches 0..runs-1 of at most ``batch``."""
    return [tuple(range(a, min(a + batch, runs))) for a in range(0, runs, batch)]


def run_all(scenario_text: str, runs: int, batch: int, telemetry_stride: int = 0, client=None,
            progress: Callable[[list[str]], None] | None = None,
            on_batch: Callable[[BatchResult], None] | None = None) -> list[dict]:
    """Every run, in index order: locally batch after batch, or one Dask task per batch on
    ``client`` (a ``distributed.Client``). Each index is counted once whatever the retries."""
    rows: dict[int, dict] = {}

    def take(res: BatchResult):
        for r in res.rows:
            if r["index"] in rows:
                raise RuntimeError(f"run {r['index']} came back twice")
            rows[r["index"]] = r
        if on_batch is not None:
            on_batch(res)

    batch = min(batch, runs)
    todo = batches(runs, batch)
    if client is None:
        built = _built_from_toml(scenario_text)
        for idx in todo:
            take(run_indices(built, idx, telemetry_stride, progress=progress, pad_to=batch))
    else:
        from distributed import as_completed

        futures = [client.submit(batch_task, scenario_text, idx, telemetry_stride, batch, pure=False,
                                 key=f"lemsim-batch-{idx[0]}-{idx[-1]}-{time.time_ns()}") for idx in todo]
        for fut in as_completed(futures):
            res = fut.result()
            if progress is not None:
                progress([r["end_reason"] for r in res.rows])
            take(res)
    missing = sorted(set(range(runs)) - set(rows))
    if missing:
        raise RuntimeError(f"runs {missing[:10]} never came back")
    return [rows[i] for i in range(runs)]


# --- statistics -----------------------------------------------------------------------------


def wilson_interval(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95 % by default)."""
    if n == 0:
        return 0.0, 1.0
    ph = successes / n
    den = 1.0 + z * z / n
    centre = (ph + z * z / (2 * n)) / den
    half = z / den * math.sqrt(ph * (1.0 - ph) / n + z * z / (4 * n * n))
    # at 0 and n successes the bound is exactly 0 and 1 (the formula leaves a rounding residue)
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def column(rows: list[dict], key: str) -> np.ndarray:
    """Column ``key`` of runs.parquet rows as floats: NaN where a row lacks it or holds a
    non-number (None, a string)."""
    return np.array([float(r[key]) if isinstance(r.get(key), (int, float)) else np.nan for r in rows])


def local_map_m(lat_deg, lon_deg, lat0_deg: float, lon0_deg: float, radius_m: float):
    """East and north (m) on the local tangent map about (lat0, lon0): equirectangular, good to
    well under a metre over a few kilometres."""
    lat, lon = np.radians(np.asarray(lat_deg, float)), np.radians(np.asarray(lon_deg, float))
    la0, lo0 = math.radians(lat0_deg), math.radians(lon0_deg)
    dlon = (lon - lo0 + np.pi) % (2 * np.pi) - np.pi
    return radius_m * dlon * math.cos(la0), radius_m * (lat - la0)


#: the share of a 2-D normal inside its 3σ ellipse (Mahalanobis distance 3): 1 − exp(−9/2),
#: 98.9 % — not the 99.7 % of ±3σ on one axis
ELLIPSE_COVERAGE = 1.0 - math.exp(-4.5)


def ellipse_points(mean, cov, k: float = 3.0, n: int = 181):
    """Points of the k-σ ellipse of a 2-D covariance (Mahalanobis distance k: it holds
    1 − exp(−k²/2) of a normal, ``ELLIPSE_COVERAGE`` at k = 3)."""
    w, v = np.linalg.eigh(np.asarray(cov, float))
    t = np.linspace(0.0, 2 * np.pi, n)
    circle = np.stack([np.cos(t), np.sin(t)])
    return (np.asarray(mean)[:, None] + v @ (k * np.sqrt(np.maximum(w, 0.0))[:, None] * circle)).T


# --- outputs --------------------------------------------------------------------------------


def write_runs(rows: list[dict], path: Path) -> Path:
    """runs.parquet: one row per run (columns: the union over rows; absent figures are null)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    names = list(dict.fromkeys(k for r in rows for k in r))
    cols = {}
    for k in names:
        vals = [r.get(k) for r in rows]
        kinds = {type(v) for v in vals if v is not None}
        if kinds <= {float, int} and float in kinds:
            cols[k] = pa.array([math.nan if v is None else float(v) for v in vals], pa.float64())
        else:
            cols[k] = pa.array(vals)
    pq.write_table(pa.table(cols), path)
    return path


def read_runs(path: Path) -> dict[str, np.ndarray]:
    import pyarrow.parquet as pq

    t = pq.read_table(path)
    return {k: t.column(k).to_numpy(zero_copy_only=False) for k in t.column_names}


def montecarlo(scenario, runs: int, out_dir: str | Path = "runs", batch: int | None = None,
               telemetry_stride: int = 0, client=None, progress: Callable | None = None,
               write_report: bool = True, lincov: bool | None = None) -> tuple[Path, list[dict]]:
    """Run the Monte Carlo of ``scenario`` (name, path or a loaded Scenario) and write
    ``OUT/<name>/montecarlo/``: runs.parquet, scenario.toml, montecarlo.json, telemetry/ (with
    a stride), report.html and figures. Returns (folder, rows).

    ``lincov``: also the linear-covariance prediction (``analysis.lincov``: lincov.json, drawn
    in the report beside the sampled footprint); None: when every dispersion is normal,
    truncated normal or uniform. True refuses a plan without such a dispersion before any run."""
    from lemsim.analysis import lincov as lincov_mod
    from lemsim.analysis import mc_report
    from lemsim.api import prepare_output
    from lemsim.sim import scenario as scenario_mod
    from lemsim.sim.provenance import scenario_toml
    from lemsim.sim.recorder import ParquetRecorder

    scn = scenario if isinstance(scenario, scenario_mod.Scenario) else scenario_mod.load(scenario)
    text = scenario_toml(scn)
    built = _built_from_toml(text)             # validates the dispersions before anything runs
    batch = batch or default_batch()
    plan = disp.plan(built)
    if lincov is None:
        lincov = lincov_mod.all_gaussian_like(plan)
    elif lincov:
        vs, _ = lincov_mod.variables(plan)       # refuses a variable dispersed twice
        if not vs:
            raise scenario_mod.ScenarioError("--lincov: no normal, truncated normal or uniform dispersion to "
                                             "linearise (Bernoulli switches, malfunctions and event times are "
                                             "left out)")
    target, staging = prepare_output(Path(out_dir) / scn.name, "montecarlo")
    (staging / "scenario.toml").write_text(text)
    tel_dir = staging / "telemetry"

    def on_batch(res: BatchResult):
        if res.telemetry:
            tel_dir.mkdir(exist_ok=True)
            for idx, tel in res.telemetry.items():
                rec = ParquetRecorder(tel_dir / f"run_{idx:06d}.parquet", keep=False,
                                      metadata={"scenario": scn.name, "run_index": str(idx)})
                rec(tel)
                rec.close()

    t0 = time.perf_counter()
    rows = run_all(text, runs, batch, telemetry_stride, client=client, progress=progress, on_batch=on_batch)
    wall = time.perf_counter() - t0
    write_runs(rows, staging / "runs.parquet")
    meta = statistics(rows, success_goal(built.config.stop_on_touchdown))
    lc = None
    if lincov:
        from lemsim.sim.run import NonFiniteError

        try:
            lc = lincov_mod.lincov(built)
        except NonFiniteError as exc:
            meta["lincov_error"] = f"the run at the dispersions' mean point went non-finite: {exc}"
        if lc is not None:
            lincov_mod.write(lc, staging / "lincov.json", lincov_mod.reference_of(built, rows),
                             float(built.params.terrain.reference_radius_m))
            meta["lincov"] = {f: {"mean": m, "sigma": sd} for f, m, sd in zip(lc.figures, lc.mean, lc.sigma)
                              if math.isfinite(m) and math.isfinite(sd)}
    meta.update({"scenario": scn.name, "runs": runs, "batch": min(batch, runs), "seed": plan.seed,  # as flown
                 "dispersions": [e.name for e in plan.entries], "wall_time_s": wall,
                 "runs_per_s": runs / wall if wall > 0 else None,
                 "workers": None if client is None else len(client.scheduler_info()["workers"]),
                 "backend": jax.default_backend()})
    (staging / "montecarlo.json").write_text(json.dumps(_plain(meta), indent=2, allow_nan=False) + "\n")
    if write_report:
        mc_report.report(rows, meta, built, staging, target, lc)
    for old in target.iterdir():
        if old.is_dir():
            shutil.rmtree(old)
        else:
            old.unlink()
    for f in sorted(staging.iterdir()):
        f.replace(target / f.name)
    staging.rmdir()
    return target, rows


def _plain(v):
    from lemsim.analysis.summary import jsonable

    return jsonable(v)


#: A run's success, by the end its scenario is flown to (``success_goal``): the end reason that
#: counts as one, and what it means
SUCCESS = {"touchdown": "landed within the gear's limits (vertical ≤ {:.0f} ft/s, horizontal ≤ {:.0f} ft/s, "
                        "tilt ≤ {:.0f}°; NASA TN D-6850)".format(GEAR_LIMITS["touchdown_vertical_speed_mps"] / FT,
                                                                 GEAR_LIMITS["touchdown_horizontal_speed_mps"] / FT,
                                                                 GEAR_LIMITS["touchdown_tilt_deg"]),
           "end time": "reached the end time (no crash, DPS propellant out, non-finite value or interruption)"}


def success_goal(stop_on_touchdown) -> str:
    """The end reason that is a success (a ``SUCCESS`` key): a scenario that stops at touchdown is
    a landing, and succeeds by a touchdown within the gear's limits; any other (an ascent, a
    rendezvous, a whole mission) by flying to its end time."""
    return "touchdown" if bool(stop_on_touchdown) else "end time"


def statistics(rows: list[dict], goal: str) -> dict:
    """Success rate (the end reason ``goal``, ``success_goal``) with its Wilson 95 % interval, the
    count of each end reason and the failed runs' indices."""
    n = len(rows)
    ok = sum(r["end_reason"] == goal for r in rows)
    lo, hi = wilson_interval(ok, n)
    reasons: dict[str, int] = {}
    for r in rows:
        reasons[r["end_reason"]] = reasons.get(r["end_reason"], 0) + 1
    return {"success": goal, "success_means": SUCCESS[goal], "successes": ok,
            "success_rate": ok / n if n else None, "success_rate_ci95": [lo, hi],
            "end_reasons": reasons, "failed_runs": [r["index"] for r in rows if r["end_reason"] != goal]}
