"""The ``lemsim`` command line: ``run``, ``scenarios``, ``channels``, ``plot``, ``compare``,
``malfunctions``, ``serve``, ``montecarlo``, ``rerun``, ``sensitivity``.

Exit codes: 0 the run ended as its scenario says (end time, touchdown, propellant out); 2 a bad
input (scenario file, field, output folder, run folder, channel name), one message and no
traceback; 3 the run went non-finite (its outputs are written, ``end_reason: "non-finite"``);
130 / 143 the run was interrupted by SIGINT / SIGTERM (outputs written,
``end_reason: "interrupted"``).
"""

from __future__ import annotations

import difflib
import fnmatch
import math
import signal
import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="lemsim — the LEM Mission Simulator (LED-440-3) in JAX.")
console = Console()


def _refuse(msg: str) -> None:
    """One message on stderr, exit 2."""
    Console(stderr=True).print(f"[red]{escape(msg)}[/red]", soft_wrap=True)
    raise typer.Exit(2)


def _summary_table(summary: dict, title: str) -> Table:
    from lemsim.analysis.summary import format_value, unit_of

    table = Table(title=title)
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_column("unit")
    for k, v in summary.items():
        if k in ("non_finite", "interrupted_by", "events"):
            continue
        table.add_row(k, format_value(v), unit_of(k))
    return table


@app.command()
def run(scenario: str = typer.Argument(None, help="Built-in scenario name or a TOML file (default: descent)."),
        out: Path = typer.Option(Path("runs"), "--out", help="Output folder; the run goes to OUT/<scenario>/."),
        no_report: bool = typer.Option(False, "--no-report", help="Skip the figures and HTML page."),
        snapshot_at: list[float] = typer.Option(
            None, "--snapshot-at", help="Write OUT/<scenario>/snapshots/t<SECONDS>.lemsnap at this time "
                                        "(s from the epoch, on a record; repeat for several). In a mission "
                                        "the surface stay skipped is not counted; the file is named by the "
                                        "record's time."),
        resume: Path = typer.Option(None, "--resume", help="Continue the run saved in this snapshot file "
                                                           "(into OUT/<scenario>-from-t<SECONDS>/).")):
    """Run a scenario closed-loop and write telemetry, summary, resolved scenario and report."""
    from lemsim import jitcache

    tag = _run_tag("run", scenario, resume, no_report)
    jitcache.prefetch(tag)             # the last such run's executables load while the rest imports
    from lemsim.api import OutputError, prepare_output, resumed_name, run_scenario
    from lemsim.lgc.alignment import AlignmentRefused
    from lemsim.pgns.aot import StarNotVisible
    from lemsim.sim import scenario as scenario_mod
    from lemsim.sim import snapshot as snapshot_mod
    from lemsim.sim.run import NonFiniteError

    snapshot_at = tuple(snapshot_at or ())
    if resume is not None and scenario is not None:
        _refuse("give a scenario or --resume FILE, not both (a snapshot holds its scenario)")
    if resume is not None and snapshot_at:
        _refuse("--snapshot-at cannot be combined with --resume")
    try:
        if resume is not None:
            header, text, _ = snapshot_mod.read(resume)
            import tomllib

            scn = scenario_mod.parse(tomllib.loads(text), source=str(resume))
            name = resumed_name(scn.name, header["time_s"])
        else:
            scn = scenario_mod.load(scenario or "descent")
            name = scn.name
    except (scenario_mod.ScenarioError, snapshot_mod.SnapshotError) as exc:
        _refuse(str(exc))
    bad = [t for t in snapshot_at if not (0.0 <= t <= scn.run.duration_s)]
    if bad:
        _refuse(f"--snapshot-at {bad[0]:g}: outside the run (0 to run.duration_s = {scn.run.duration_s:g} s)")
    record_s = 1.0 / scn.run.record_rate_hz
    off = [t for t in snapshot_at if abs(t / record_s - round(t / record_s)) > 1e-6]
    if off:
        k = math.floor(off[0] / record_s)
        _refuse(f"--snapshot-at {off[0]:g}: not at a record (every {record_s:g} s: e.g. {k * record_s:g} "
                f"or {(k + 1) * record_s:g})")
    if snapshot_at and scn.alignment is not None:
        _refuse("--snapshot-at: an [alignment] run takes no snapshots")
    try:
        prepare_output(out, name)                # refuse an unusable --out before anything runs
    except OutputError as exc:
        _refuse(str(exc))
    code = 0
    bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                   TextColumn("{task.completed:,.0f}/{task.total:,.0f} s simulated"),
                   TimeElapsedColumn(), console=console, transient=False)
    task = None

    def progress(t: float) -> None:              # the bar appears once the run is running
        nonlocal task
        if task is None:
            bar.start()
            task = bar.add_task(scn.name, total=scn.run.duration_s)
        bar.update(task, completed=t)

    try:
        result = run_scenario(scenario or "descent", out_dir=out, write_report=not no_report, progress=progress,
                              snapshot_at=snapshot_at, resume=resume)
    except (scenario_mod.ScenarioError, OutputError, AlignmentRefused, StarNotVisible,
            snapshot_mod.SnapshotError) as exc:
        bar.stop()
        _refuse(str(exc))
    except NonFiniteError as exc:
        result = exc.result
        code = 3
    end = float(result.summary.get("end_time_s") or 0.0)
    progress(end)
    bar.update(task, total=max(end, 1e-9), completed=end)       # the bar ends where the run ended
    bar.stop()
    reason = result.summary["end_reason"]
    console.print(_summary_table(result.summary, f"lemsim run {scn.name}: {reason}"))
    if code == 3:
        console.print(f"[red]run stopped: {escape(result.summary.get('non_finite', 'non-finite'))}[/red]")
    if reason == "interrupted":
        code = 128 + signal.Signals[result.summary.get("interrupted_by", "SIGINT")].value
        console.print(f"[yellow]run interrupted at t = {end:,.1f} s; the outputs hold what was "
                      "simulated[/yellow]")
    if result.summary.get("snapshots_not_taken_s"):
        console.print("[yellow]no snapshot at " + ", ".join(f"{t:g}" for t in result.summary["snapshots_not_taken_s"])
                      + f" s: the run ended at {end:,.1f} s[/yellow]")
    console.print(f"outputs in {result.out_dir}/:")
    for f in result.files:
        console.print(f"  {f.name}", soft_wrap=True, highlight=False)
    jitcache.remember(tag)
    raise typer.Exit(code)


def _run_tag(command: str, scenario: str | None, resume: Path | None, no_report: bool) -> str:
    """What names a `lemsim run` (or `rerun`) for lemsim.jitcache's prefetch list: its arguments,
    and the contents of the scenario or snapshot file it reads (a built-in name is covered by the
    code fingerprint)."""
    import hashlib

    source = resume if resume is not None else scenario
    digest = ""
    if source is not None and Path(source).is_file():
        try:
            digest = hashlib.sha256(Path(source).read_bytes()).hexdigest()
        except OSError:
            pass
    return repr((command, scenario or "descent", str(resume), no_report, digest))


@app.command()
def scenarios():
    """List the built-in scenarios."""
    from lemsim.sim import scenario as scenario_mod

    table = Table(title="built-in scenarios")
    table.add_column("name", no_wrap=True)
    table.add_column("description")
    for name in scenario_mod.builtin_names():
        table.add_row(name, scenario_mod.load(name).description)
    console.print(table)


def _match(names: list[str], pattern: str) -> list[str]:
    """Channels matching a glob (``imu.*``) or, without wildcards, containing the text."""
    if any(ch in pattern for ch in "*?["):
        return [n for n in names if fnmatch.fnmatchcase(n, pattern)]
    return [n for n in names if pattern in n]


@app.command()
def channels(pattern: str = typer.Argument(None, help="Glob (imu.*) or text the name contains.")):
    """List the telemetry channels (full names, unit, frame, description), one per line."""
    from lemsim.sim.telemetry import all_channels

    chans = all_channels()
    if pattern:
        keep = set(_match([c.name for c in chans], pattern))
        chans = [c for c in chans if c.name in keep]
        if not chans:
            _refuse(f"no channel matches {pattern!r} (lemsim channels lists them all)")
    width = max(len(c.name) for c in chans)
    uw = max(len(c.unit) for c in chans)
    fw = max(len(c.frame) for c in chans)
    for c in chans:   # plain lines: names are never cut, whatever the terminal width
        typer.echo(f"{c.name:<{width}}  {c.unit:<{uw}}  {c.frame:<{fw}}  {c.description}")


def _run_folder(path: Path) -> Path:
    p = path / "telemetry.parquet" if path.is_dir() else path
    if not p.is_file():
        _refuse(f"{path} is not a run folder (no telemetry.parquet)")
    return p


def _read_table(reader, path: Path):
    """``reader(path)`` of a Parquet file lemsim wrote; a file that is not one is refused naming it."""
    import pyarrow as pa

    try:
        return reader(path)
    except (pa.ArrowException, OSError, KeyError, ValueError) as exc:
        _refuse(f"{path}: not a readable lemsim Parquet file ({type(exc).__name__}: {str(exc)[:200]})")


def _channel_args(tel: dict, wanted: list[str]) -> list[str]:
    out = []
    for w in wanted:
        if w in tel:
            out.append(w)
            continue
        matched = _match(list(tel), w) if any(ch in w for ch in "*?[") else []
        if matched:
            out.extend(matched)
            continue
        near = difflib.get_close_matches(w, list(tel), n=3)
        hint = f"; did you mean {' or '.join(near)}?" if near else " (lemsim channels lists them)"
        _refuse(f"no channel {w!r} in the telemetry{hint}")
    return out


def _overlay(runs: list[tuple[str, dict]], names: list[str], title: str, output: Path) -> Path:
    """One panel per unit; every channel of every run on the panel of its unit."""
    from lemsim.analysis.report import plt, series
    from lemsim.sim.telemetry import channel_map

    cmap = channel_map()
    units: dict[str, list[str]] = {}
    for n in names:
        units.setdefault(cmap[n].unit if n in cmap else "", []).append(n)
    fig, axes = plt.subplots(len(units), 1, figsize=(10, 3.2 * len(units)), sharex=True, squeeze=False)
    for ax, (unit, chans) in zip(axes[:, 0], units.items()):
        for label, tel in runs:
            for n in chans:
                ax.plot(tel["time_s"], series(tel, n), lw=1.0,
                        label=n if len(runs) == 1 else f"{label}: {n}")
        ax.set_ylabel(unit or "-")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1, 0].set_xlabel("time from epoch (s)")
    axes[0, 0].set_title(title)
    fig.tight_layout()
    try:
        fig.savefig(output, dpi=90)
    except OSError as exc:
        _refuse(f"cannot write {output}: {exc.strerror or exc}")
    finally:
        plt.close(fig)
    return output


@app.command()
def plot(run_dir: Path = typer.Argument(..., metavar="RUN", help="Run folder (or its telemetry.parquet)."),
         channel: list[str] = typer.Argument(..., help="Channel names or globs (true.altitude_m, imu.gimbal_*)."),
         output: Path = typer.Option(None, "--output", "-o", help="PNG to write (default RUN/plot-<channel>.png).")):
    """Plot channels of a run against time (one panel per unit)."""
    from lemsim.sim.recorder import read

    path = _run_folder(run_dir)
    tel = _read_table(read, path)
    names = _channel_args(tel, channel)
    output = output or path.parent / f"plot-{names[0]}.png"
    _overlay([(path.parent.name, tel)], names, f"{path.parent.name}", output)
    typer.echo(str(output))


_COMPARE_DEFAULT = ["true.altitude_m", "true.altitude_rate_mps", "true.inertial_speed_mps", "dps.throttle",
                    "true.pitch_deg", "true.mass_kg"]


@app.command()
def compare(run_a: Path = typer.Argument(..., metavar="RUN_A"), run_b: Path = typer.Argument(..., metavar="RUN_B"),
            channel: list[str] = typer.Option(None, "--channel", "-c",
                                              help="Channel to overlay (repeat; default altitude, rates, "
                                                   "throttle, pitch, mass)."),
            output: Path = typer.Option(None, "--output", "-o",
                                        help="PNG to write (default compare-<A>-<B>.png here).")):
    """Overlay channels of two runs and print their summaries side by side."""
    import json

    from lemsim.analysis.summary import format_value, unit_of
    from lemsim.sim.recorder import read

    pa, pb = _run_folder(run_a), _run_folder(run_b)
    ta, tb = _read_table(read, pa), _read_table(read, pb)
    la, lb = pa.parent.name, pb.parent.name
    if la == lb:
        la, lb = str(pa.parent), str(pb.parent)
    names = _channel_args(ta, channel or _COMPARE_DEFAULT)
    _channel_args(tb, names)
    output = output or Path(f"compare-{pa.parent.name}-{pb.parent.name}.png")
    _overlay([(la, ta), (lb, tb)], names, f"{la} vs {lb}", output)
    sums = []
    for p in (pa, pb):
        try:
            sums.append(json.loads((p.parent / "summary.json").read_text()))
        except (OSError, ValueError):
            sums.append({})
    table = Table(title=f"{la} vs {lb}")
    for col in ("quantity", la, lb, "unit"):
        table.add_column(col, justify="right" if col in (la, lb) else "left")
    keys = list(dict.fromkeys([*sums[0], *sums[1]]))
    for k in keys:
        va, vb = sums[0].get(k), sums[1].get(k)
        if isinstance(va, (list, dict)) or isinstance(vb, (list, dict)):
            continue
        table.add_row(k, "" if k not in sums[0] else format_value(va),
                      "" if k not in sums[1] else format_value(vb), unit_of(k))
    console.print(table)
    typer.echo(str(output))


def _mc_client(workers: int | None, scheduler: str | None):
    """A Dask client: a LocalCluster of ``workers`` processes on 127.0.0.1 (one thread each,
    dashboard on loopback only), or the existing scheduler at ``scheduler``; None: run here."""
    if workers is None and scheduler is None:
        return None, None
    if workers is not None and scheduler is not None:
        _refuse("give --workers or --scheduler, not both")
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        _refuse("--workers/--scheduler need Dask: pip install 'lemsim[distributed]'")
    if scheduler is not None:
        return Client(scheduler), None
    if workers < 1:
        _refuse(f"--workers must be ≥ 1 (got {workers})")
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address="127.0.0.1:0")
    return Client(cluster), cluster


@app.command()
def montecarlo(scenario: str = typer.Argument(..., help="Built-in scenario name or a TOML file with \\[dispersions]."),
               runs: int = typer.Option(..., "--runs", "-n", help="Number of runs (indices 0 … N-1)."),
               batch: int = typer.Option(None, "--batch", help="Runs per vmapped batch (default 100; 4096 when "
                                                             "JAX sees a GPU)."),
               out: Path = typer.Option(Path("runs"), "--out", help="Outputs go to OUT/<scenario>/montecarlo/."),
               workers: int = typer.Option(None, "--workers", help="Start a local Dask cluster of W worker processes."),
               scheduler: str = typer.Option(None, "--scheduler", help="Use the Dask scheduler at ADDR (tcp://host:port)."),
               telemetry_stride: int = typer.Option(0, "--telemetry-every", help="Keep every k-th telemetry record "
                                                                                "of each run (0: none)."),
               no_report: bool = typer.Option(False, "--no-report", help="Skip the figures and HTML page."),
               lincov: bool = typer.Option(None, "--lincov/--no-lincov",
                                           help="Also predict the footprint by linear covariance (lincov.json, "
                                                "drawn in the report); default: when every dispersion is normal, "
                                                "truncated normal or uniform.")):
    """Dispersed runs in vmapped batches: runs.parquet (one row per run), statistics and report."""
    from rich.progress import MofNCompleteColumn, TimeRemainingColumn

    from lemsim.analysis import montecarlo as mc
    from lemsim.api import OutputError
    from lemsim.sim import scenario as scenario_mod

    if runs < 1:
        _refuse(f"--runs must be ≥ 1 (got {runs})")
    if batch is not None and batch < 1:
        _refuse(f"--batch must be ≥ 1 (got {batch})")
    if telemetry_stride < 0:
        _refuse(f"--telemetry-every must be ≥ 0 (got {telemetry_stride})")
    try:
        scn = scenario_mod.load(scenario)
    except scenario_mod.ScenarioError as exc:
        _refuse(str(exc))
    goal = mc.success_goal(scn.run.stop_on_touchdown)
    counts = {"done": 0, "failed": 0}
    bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn(("landed" if goal == "touchdown" else "to the end")
                              + " {task.fields[done]:,}  failed {task.fields[failed]:,}"),
                   TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), console=console)
    task = bar.add_task(scn.name, total=runs, done=0, failed=0)

    def progress(reasons: list[str]) -> None:
        for r in reasons:
            counts["done" if r == goal else "failed"] += 1
        bar.update(task, advance=len(reasons), **counts)

    client, cluster = _mc_client(workers, scheduler)
    try:
        with bar:
            folder, rows = mc.montecarlo(scn, runs, out, batch=batch, telemetry_stride=telemetry_stride,
                                         client=client, progress=progress, write_report=not no_report,
                                         lincov=lincov)
    except (scenario_mod.ScenarioError, OutputError) as exc:
        _refuse(str(exc))
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    stats = mc.statistics(rows, goal)
    lo, hi = stats["success_rate_ci95"]
    console.print(f"{stats['successes']:,} of {runs:,} {stats['success_means']} "
                  f"(success rate {stats['success_rate']:.3f}, 95 % CI [{lo:.3f}, {hi:.3f}]); end reasons: "
                  + ", ".join(f"{k} {v:,}" for k, v in stats["end_reasons"].items()))
    if stats["failed_runs"]:
        shown = ", ".join(str(i) for i in stats["failed_runs"][:20])
        more = " …" if len(stats["failed_runs"]) > 20 else ""
        console.print(f"failed runs: {shown}{more} (lemsim rerun {folder} INDEX)", soft_wrap=True, highlight=False)
    if (folder / "lincov.json").is_file():
        _print_lincov(folder / "lincov.json")
    console.print(f"outputs in {folder}/", soft_wrap=True, highlight=False)


def _print_lincov(path: Path) -> None:
    import json

    d = json.loads(path.read_text())
    fp = d.get("footprint")
    if fp:
        console.print(f"linear covariance: touchdown σ east {fp['sigma_east_m']:.4g} m, north "
                      f"{fp['sigma_north_m']:.4g} m; 3σ ellipse {fp['ellipse_3sigma_semi_major_m']:.4g} × "
                      f"{fp['ellipse_3sigma_semi_minor_m']:.4g} m (major axis at {fp['ellipse_major_azimuth_deg']:.1f}° "
                      "from north)", soft_wrap=True, highlight=False)
    else:
        console.print(f"linear covariance: no touchdown at the mean point ({d['end_reason_at_mean']}); the mean "
                      f"and σ of {len(d['figures'])} figures in {path}", soft_wrap=True, highlight=False)
    if d["excluded"]:
        console.print("  left out of the linear model: " + ", ".join(x["name"] for x in d["excluded"]),
                      soft_wrap=True, highlight=False)


@app.command()
def rerun(mc_dir: Path = typer.Argument(..., metavar="MONTECARLO_DIR", help="A Monte Carlo output folder."),
          index: int = typer.Argument(..., help="Run index (a row of runs.parquet)."),
          out: Path = typer.Option(None, "--out", help="Output folder (default MONTECARLO_DIR); the run goes to "
                                                       "OUT/<scenario>-run<INDEX>/."),
          no_report: bool = typer.Option(False, "--no-report", help="Skip the figures and HTML page.")):
    """Repeat one Monte Carlo run as a single run with full telemetry and report."""
    from lemsim import jitcache

    tag = _run_tag("rerun", str(mc_dir / "scenario.toml"), None, no_report)
    jitcache.prefetch(tag)             # any run of this Monte Carlo uses the same executables
    from lemsim.analysis import montecarlo as mc
    from lemsim.api import OutputError
    from lemsim.sim import scenario as scenario_mod

    if not (mc_dir / "scenario.toml").is_file():
        _refuse(f"{mc_dir} is not a Monte Carlo folder (no scenario.toml)")
    if index < 0:
        _refuse(f"INDEX must be ≥ 0 (got {index})")
    runs_file = mc_dir / "runs.parquet"
    recorded = None
    if runs_file.is_file():
        cols = _read_table(mc.read_runs, runs_file)
        hit = [k for k, i in enumerate(cols["index"]) if int(i) == index]
        if not hit:
            _refuse(f"run {index} is not in {runs_file} (indices 0 … {len(cols['index']) - 1})")
        recorded = {k: v[hit[0]] for k, v in cols.items()}
    try:
        result, row = mc.rerun(mc_dir, index, out_dir=out, write_report=not no_report)
    except (scenario_mod.ScenarioError, OutputError) as exc:
        _refuse(str(exc))
    console.print(_summary_table(result.summary, f"lemsim rerun {index}: {row['end_reason']}"))
    if recorded is not None:
        same = mc.rows_equal(row, recorded)
        console.print("equal to its row in runs.parquet" if same else
                      f"[red]differs from its row in runs.parquet: {', '.join(mc.row_differences(row, recorded))}[/red]")
    console.print(f"outputs in {result.out_dir}/:")
    for f in result.files:
        console.print(f"  {f.name}", soft_wrap=True, highlight=False)
    jitcache.remember(tag)


@app.command()
def sensitivity(scenario: str = typer.Argument(..., help="Built-in scenario name or a TOML file."),
                wrt: str = typer.Option(None, "--wrt", help="Parameter paths, comma-separated (propulsion.dps_"
                                                             "exhaust_velocity_mps,imu.accel.bias_mps2[0]); "
                                                             "state.PATH for an initial-state leaf."),
                dispersions: bool = typer.Option(False, "--dispersions",
                                                 help="Instead of --wrt: the scenario's \\[dispersions] (normal, "
                                                      "truncated normal, uniform), the Jacobian at their mean "
                                                      "point, and the linear covariance (lincov.json)."),
                out: Path = typer.Option(Path("runs"), "--out", help="Outputs go to OUT/<scenario>/sensitivity/."),
                check: bool = typer.Option(False, "--check",
                                           help="Also fly each variable at x ± step and set the runs' slopes "
                                                "beside the derivative (check.txt, check.json), flagging "
                                                "'nonlinear' (one-sided slopes disagree: a kink or a curve), "
                                                "'differs' (the derivative is not the runs' mean slope), "
                                                "'ends' (a run ended otherwise) and 'scatter' (the loop's own "
                                                "scatter, four runs at ~1e-6 of the steps, hides the slope)."),
                step: str = typer.Option(None, "--step",
                                         help="With --check and --wrt: the step h in each variable's units, one "
                                              "for all or one per variable, comma-separated (with --dispersions "
                                              "each variable's σ).")):
    """Jacobian of the summary figures w.r.t. parameters through the whole run (forward-mode autodiff)."""
    import numpy as np

    from lemsim.analysis import derivative_check as dcheck
    from lemsim.analysis import lincov as lincov_mod
    from lemsim.analysis import sensitivity as sens_mod
    from lemsim.api import OutputError, prepare_output
    from lemsim.sim import dispersions as disp
    from lemsim.sim import scenario as scenario_mod
    from lemsim.sim.run import NonFiniteError

    if (wrt is None) == (not dispersions):
        _refuse("give --wrt PATH[,PATH…] or --dispersions (one of them)")
    try:
        scn = scenario_mod.load(scenario)
        built = scenario_mod.build(scn)
        variables = None
        if dispersions:
            if scn.dispersions is None:
                raise scenario_mod.ScenarioError(f"--dispersions: the scenario {scn.name} has no [dispersions]")
            variables, excluded = lincov_mod.variables(disp.plan(built))
            if not variables:
                raise scenario_mod.ScenarioError(
                    "--dispersions: no normal, truncated normal or uniform dispersion to linearise (left out: "
                    + ", ".join(x["name"] for x in excluded) + ")")
            wrt = ",".join(v.wrt for v in variables)
        names = sens_mod.parse_wrt(wrt, built.params, built.state)
        steps = _check_steps(check, step, variables, len(names))
        target, staging = prepare_output(out / scn.name, "sensitivity")
    except (scenario_mod.ScenarioError, OutputError) as exc:
        _refuse(str(exc))
    bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                   TextColumn("{task.completed:,.0f}/{task.total:,.0f} s simulated"), TimeElapsedColumn(),
                   console=console)
    task = bar.add_task(f"{scn.name} (tangents)", total=scn.run.duration_s)
    lc = None
    try:
        with bar:
            tick = lambda t: bar.update(task, completed=t)  # noqa: E731
            if variables is None:
                result = sens_mod.sensitivity(built, wrt, progress=tick)
            else:
                lc, result = lincov_mod.lincov(built, progress=tick, with_sensitivity=True)
    except NonFiniteError as exc:
        console.print(f"[red]the run went non-finite: {escape(str(exc))}[/red]")
        raise typer.Exit(3)
    checked = None
    if steps is not None:
        at = built if variables is None else lincov_mod.at_mean(built, variables)
        bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                       TextColumn("{task.completed:,.0f}/{task.total:,.0f} runs"), TimeElapsedColumn(), console=console)
        task = bar.add_task(f"{scn.name} (runs at ±step)", total=2 * len(steps) + 1 + len(dcheck.SCATTER_MOVES))
        try:
            with bar:
                checked = dcheck.check(at, result, steps, progress=lambda k, n: bar.update(task, completed=k))
        except NonFiniteError as exc:
            console.print(f"[red]a run at ±step went non-finite: {escape(str(exc))}[/red]")
            raise typer.Exit(3)
    files = sens_mod.write(result, staging, scn.name)
    if checked is not None:
        files += dcheck.write(checked, staging, scn.name)
    if lc is not None:
        ref = lincov_mod.reference_of(built)
        if ref is None and math.isfinite(lc.figure(lincov_mod.LAT)[0]):
            ref = (lc.figure(lincov_mod.LAT)[0], lc.figure(lincov_mod.LON)[0])
        files.append(lincov_mod.write(lc, staging / "lincov.json", ref,
                                      float(built.params.terrain.reference_radius_m)))
    for old in [*target.glob("sensitivity.*"), *target.glob("lincov.json"), *target.glob("check.*")]:
        old.unlink()
    for f in files:
        f.replace(target / f.name)
    staging.rmdir()
    typer.echo(result.table())
    if lc is not None:
        _print_lincov(target / "lincov.json")
    if checked is not None:
        flagged = checked.flagged()
        told = [x for x in flagged if x[2] != "scatter"]
        scattered = sorted({f for f, _, why in flagged if why == "scatter"}, key=checked.figures.index)
        n = len(checked.wrt) * int(np.isfinite(checked.values).sum())
        console.print(f"check (runs at ±step): {len(flagged)} of {n} derivatives flagged"
                      + (f", {len(flagged) - len(told)} of them 'scatter'" if scattered else "")
                      + (":" if told else ""), soft_wrap=True, highlight=False)
        for f, w, why in told:
            console.print(f"  {f} / {w}: {why}", soft_wrap=True, highlight=False)
        if scattered:
            d = {f: checked.scatter[checked.figures.index(f)] for f in scattered}
            console.print("  scatter — the loop's own scatter D hides the slope over ±step (single runs cannot check "
                          "these; a Monte Carlo fit can): " + ", ".join(f"{f} (D {d[f]:.3g})" for f in scattered),
                          soft_wrap=True, highlight=False)
    console.print(f"end reason {result.end_reason} at {result.end_time_s:,.1f} s; outputs in {target}/",
                  soft_wrap=True, highlight=False)


def _check_steps(check: bool, step: str | None, variables, n: int):
    """The --check steps (one per variable), or None without --check; refuses bad combinations."""
    import numpy as np

    if not check:
        if step is not None:
            _refuse("--step is for --check")
        return None
    if variables is not None:
        if step is not None:
            _refuse("--step: with --dispersions the steps are the dispersions' σ")
        return np.array([v.sigma for v in variables])
    if step is None:
        _refuse("--check with --wrt needs --step H[,H…] (the variables' units)")
    try:
        h = np.array([float(x) for x in step.split(",")])
    except ValueError:
        _refuse(f"--step {step!r}: give numbers, comma-separated")
    if h.size == 1:
        h = np.full(n, h[0])
    if h.size != n:
        _refuse(f"--step: {h.size} values for {n} variables (give one for all or one per variable)")
    if not np.all(np.isfinite(h)) or np.any(h <= 0.0):
        _refuse(f"--step {step!r}: every step must be positive and finite")
    return h


@app.command()
def malfunctions(pattern: str = typer.Argument(None, help="Glob (rcs-*) or text the name contains.")):
    """List the malfunction catalogue: name, seed id, the parameter leaves it sets, and its effect."""
    from lemsim.sim import malfunctions as malf

    names = [m.name for m in malf.MALFUNCTIONS]
    chosen = set(_match(names, pattern) if pattern else names)
    if not chosen:
        _refuse(f"no malfunction matches {pattern!r}")
    for m in malf.MALFUNCTIONS:
        if m.name not in chosen:
            continue
        sets = ", ".join(f"{p} = {v}" for p, v in m.sets.items())
        typer.echo(f"{m.name}\t{m.seed_id or '-'}\t{sets}\t{m.effect}")


@app.command()
def serve(scenario: str = typer.Argument("descent", help="Built-in scenario to load first."),
          host: str = typer.Option("127.0.0.1", "--host", help="Address to bind (another than loopback needs "
                                                                "--allow-remote)."),
          port: int = typer.Option(8440, "--port", min=1, max=65535),
          allow_remote: bool = typer.Option(False, "--allow-remote",
                                            help="Serve other machines (a token is then required)."),
          token: str = typer.Option(None, "--token", help="The token clients must send (default: generated)."),
          out: Path = typer.Option(Path("runs/station"), "--out", help="Folder for the recorded runs."),
          rate: str = typer.Option("1", "--rate", help="Initial time acceleration: 1, 2, 10 or max.")):
    """The instructor station and the crew displays in the browser (real-time simulation)."""
    from lemsim.station.engine import RATES, CommandError, station_scenarios

    if scenario not in station_scenarios():
        _refuse(f"no station scenario {scenario!r}; choose one of {', '.join(station_scenarios())}")
    if rate not in RATES:
        _refuse(f"--rate must be one of {', '.join(RATES)}")
    from lemsim.station.server import serve as serve_station

    try:
        serve_station(scenario, host=host, port=port, allow_remote=allow_remote, token=token, out_dir=out,
                      rate=rate, log=typer.echo)
    except CommandError as exc:
        _refuse(str(exc))


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
