"""The Python API in one call: ``run_scenario("doi")``.

    from lemsim.api import run_scenario
    result = run_scenario("doi", out_dir="runs")
    result.summary["delta_v_mps"], result.telemetry["true.altitude_m"]

A run writes its outputs into a staging folder ``OUT/.<name>.partial/`` and moves them into
``OUT/<name>/`` when everything is written, removing the outputs of an earlier run there, so
the folder always holds the outputs of one run. SIGINT and SIGTERM end the run after the chunk
in progress; the outputs are then written as usual with ``end_reason: "interrupted"``. A run that
goes non-finite keeps the records before the bad one, writes its outputs with
``end_reason: "non-finite"`` and raises :class:`lemsim.sim.run.NonFiniteError`.
"""

from __future__ import annotations

import dataclasses
import shutil
import signal
import time
from pathlib import Path
from typing import Callable

import numpy as np

from lemsim.analysis import report
from lemsim.analysis.summary import summarize
from lemsim.sim import scenario as scenario_mod
from lemsim.sim.provenance import run_metadata, scenario_toml
from lemsim.sim.recorder import ParquetRecorder
from lemsim.sim.run import NonFiniteError, run, stop_on_signals

#: what a run folder may hold from an earlier run (removed before the new outputs move in)
RUN_OUTPUTS = ("telemetry.parquet", "summary.json", "report.html", "scenario.toml", "*.png")  # and snapshots/


class OutputError(ValueError):
    """The output folder cannot be used (cannot be created, is a file, is not writable)."""


@dataclasses.dataclass
class RunResult:
    summary: dict
    telemetry: dict
    out_dir: Path | None
    built: scenario_mod.Built
    files: list[Path] = dataclasses.field(default_factory=list)
    error: NonFiniteError | None = None


def prepare_output(out_dir: str | Path, name: str) -> tuple[Path, Path]:
    """(target, staging) folders for a run, created and checked before anything runs."""
    target = Path(out_dir) / name
    staging = Path(out_dir) / f".{name}.partial"
    for path in (Path(out_dir), target):
        if path.exists() and not path.is_dir():
            raise OutputError(f"output folder {path} is a file, not a folder (choose another --out)")
    try:
        target.mkdir(parents=True, exist_ok=True)
        if staging.exists():
            shutil.rmtree(staging)          # left by a run that was killed
        staging.mkdir()
        probe = staging / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"output folder {target} cannot be used: {exc.strerror or exc}") from None
    return target, staging


def _publish(staging: Path, target: Path) -> list[Path]:
    """Move the staged outputs into ``target`` after removing an earlier run's outputs."""
    for pattern in RUN_OUTPUTS:
        for old in target.glob(pattern):
            if old.is_file():
                old.unlink()
    if (target / "snapshots").is_dir():
        shutil.rmtree(target / "snapshots")
    files = []
    for f in sorted(staging.iterdir()):
        dest = target / f.name
        f.replace(dest)
        files.extend(sorted(dest.iterdir()) if dest.is_dir() else [dest])
    staging.rmdir()
    return files


def resumed_name(scenario_name: str, time_s: float) -> str:
    """The run name of a run resumed from a snapshot at ``time_s`` (its own output folder)."""
    return f"{scenario_name}-from-t{time_s:g}"


def run_scenario(name_or_path: str | Path = "descent", out_dir: str | Path | None = "runs",
                 progress: Callable[[float], None] | None = None, write_report: bool = True,
                 overrides: Callable | None = None, handle_signals: bool = True,
                 snapshot_at: tuple[float, ...] = (), resume: str | Path | None = None,
                 run_name: str | None = None) -> RunResult:
    """Load, validate, build and run a scenario; write its outputs under ``out_dir/<name>/``.

    ``overrides(built) -> built`` may replace params or state before the run (dispersions,
    malfunctions). With ``out_dir=None`` nothing is written. ``run_name`` names the output folder
    instead of the scenario's name (``lemsim rerun``: ``<name>-run<index>``). A non-finite run writes its
    outputs and then raises ``NonFiniteError`` (its ``result`` attribute holds the RunResult).
    ``snapshot_at`` (s from the epoch) writes ``snapshots/t<SECONDS>.lemsnap`` in the run folder at
    each time; ``resume`` (a snapshot file; ``name_or_path`` is then ignored) continues that run
    from its snapshot into ``out_dir/<scenario>-from-t<SECONDS>/`` (sim/snapshot.py).
    """
    from lemsim.sim import snapshot as snapshot_mod

    snap = None
    if resume is not None:
        built, snap = snapshot_mod.restore(resume)
        scn = built.scenario
        name = resumed_name(scn.name, snap.header["time_s"])
    else:
        scn = scenario_mod.load(name_or_path)
        name = scn.name
    target = staging = None
    if out_dir is not None:
        target, staging = prepare_output(out_dir, run_name or name)
    try:
        if snap is None:
            built = scenario_mod.build(scn)
        if overrides is not None:
            built = overrides(built)
    except BaseException:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
        raise
    sink = None
    on_snapshot = None
    taken: list[float] = []                      # the snapshot_at times written (flown time)
    resolved = scenario_toml(scn)
    if staging is not None:
        (staging / "scenario.toml").write_text(resolved)
        meta = run_metadata(scn)
        if snap is not None:
            meta["lemsim.resumed_from"] = str(resume)
        sink = ParquetRecorder(staging / "telemetry.parquet", metadata=meta)
        if snapshot_at:
            def on_snapshot(state, record, records_written, t_flown):
                # named and headed by the record's time from the epoch (a mission's skipped surface
                # stay in it); snapshot_at counts flown time
                t = float(np.asarray(record["time_s"]))
                snapshot_mod.save(staging / "snapshots" / f"t{t:g}.lemsnap", scn.name, resolved, built.params,
                                  state, record, records_written, t)
                taken.append(t_flown)
    t0 = time.perf_counter()
    aligned = None
    error: NonFiniteError | None = None
    signals = stop_on_signals() if handle_signals else _no_signals()
    with signals as stop:
        try:
            if scn.alignment is not None:
                from lemsim.sim.procedures import run_alignment

                aligned = run_alignment(built, sink=sink, progress=progress, stop=stop)
                state, reason, tel = aligned.state, aligned.reason, aligned.telemetry
            else:
                state, reason, tel = run(built.params, built.state, built.config, sink=sink,
                                         progress=progress, stop=stop, snapshot_at=tuple(snapshot_at),
                                         on_snapshot=on_snapshot,
                                         first_record=None if snap is None else snap.record)
        except NonFiniteError as exc:
            error = exc
            state, reason, tel = exc.state, "non-finite", exc.telemetry
        finally:
            if sink is not None:
                sink.close()
        wall = time.perf_counter() - t0
        if sink is not None:
            tel = sink.kept()
        summary = summarize(scn.name, scn.epoch_utc, reason, tel, built.params, state)
        from lemsim.sim.events import record as events_record

        fired = events_record(built.params.events, state.switches)
        if fired:
            summary["events"] = fired
        if snap is not None:
            summary["resumed_from"] = str(resume)
            summary["resumed_at_s"] = snap.header["time_s"]
        if error is not None:
            summary["non_finite"] = str(error)
        missed = [] if on_snapshot is None else \
            [t for t in snapshot_at if not any(abs(t - k) <= 1e-6 * max(1.0, t) for k in taken)]
        if missed:                                # the run ended before them
            summary["snapshots_not_taken_s"] = sorted(missed)
        if reason == "interrupted" and getattr(stop, "signum", None) is not None:
            summary["interrupted_by"] = signal.Signals(stop.signum).name
        summary["wall_time_s"] = wall
        # the frames this process flew (a resumed run's from its snapshot; a mission's skipped stay none)
        flown = (int(np.asarray(state.frame)) - int(np.asarray(built.state.frame))) * float(built.params.dt_s)
        summary["real_time_factor"] = flown / wall if wall > 0 else None
        if aligned is not None:
            summary.update(aligned.summary)
        files: list[Path] = []
        if staging is not None:
            if write_report and tel:
                figs = report.figures(tel, staging, summary)
                if aligned is not None:
                    from lemsim.sim.procedures import alignment_figure

                    figs.insert(0, alignment_figure(tel, aligned.summary, staging))
                report.html_report(summary, figs, staging / "report.html", scn.description)
            report.write_summary(summary, staging / "summary.json")
            files = _publish(staging, target)
    result = RunResult(summary=summary, telemetry=tel, out_dir=target, built=built, files=files, error=error)
    if error is not None:
        error.result = result
        raise error
    return result


class _no_signals:
    def __enter__(self):
        return lambda: False

    def __exit__(self, *exc):
        return False
