"""Monte Carlo benchmark (issue 15): single-landing wall time, per-landing cost of vmapped
batches through ``analysis.montecarlo`` (the batches ``lemsim montecarlo`` flies: early stop,
per-member end reasons, summaries), compile times, ``lemsim montecarlo`` end to end, the cost of
a K-parameter sensitivity against one run, and a large batch on a GPU.

Prints figures; asserts nothing. Aims (issue 15): one landing ≤ 0.25 s; ≤ 12 ms per landing per
core in batches; batch compile ≤ 10 s; a 30-parameter sensitivity ≤ 5 × one run; 1,000,000
landings in ≤ 5 min on one H100. Run (the small settings first; 10,000 is long on 2 cores):

  .venv/bin/python benchmarks/bench_montecarlo.py                          # single + batch 100
  .venv/bin/python benchmarks/bench_montecarlo.py --batches 100 1000 10000 --e2e-runs 10000
  .venv/bin/python benchmarks/bench_montecarlo.py --batches --sensitivity 1 10 30
  .venv/bin/python benchmarks/bench_montecarlo.py --no-cache               # true compile times
  .venv/bin/python benchmarks/bench_montecarlo.py --gpu-batch 100000       # default when JAX sees a GPU

Compile figures with the persistent cache on (the default, ~/.cache/lemsim/jax) are cache
loads once the cache holds the program; ``--no-cache`` turns it off for this process.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(__file__))
import machine_speed  # noqa: E402

#: candidate variables of the sensitivity benchmark (vector leaves give one per element); the
#: first K that the scenario has are taken
SENSITIVITY_CANDIDATES = [
    "imu.gyro.fixed_drift_meru", "imu.accel.bias_mps2", "imu.accel.scale_factor", "state.lem.omega_body_radps",
    "state.lem.velocity_mps", "state.lem.position_m", "propulsion.dps_exhaust_velocity_mps", "mass.descent_dry_kg",
    "mass.ascent_dry_kg", "propulsion.dps_rated_thrust_n", "propulsion.dps_lag_s", "state.lem.dps_propellant_kg",
    "mass.descent_dry_cg_m", "mass.ascent_dry_cg_m", "lgc.nav.site_radius_m", "propulsion.dps_min_throttle",
]


def _load():
    try:
        return os.getloadavg()
    except OSError:
        return (float("nan"),) * 3


def single(built) -> float:
    """One landing through ``sim.run.run`` (the nominal values): first call and best of three."""
    from lemsim.sim.run import run

    t = time.perf_counter()
    final, reason, _ = run(built.params, built.state, built.config)
    first = time.perf_counter() - t
    walls = []
    for _ in range(3):
        t = time.perf_counter()
        final, reason, _ = run(built.params, built.state, built.config)
        walls.append(time.perf_counter() - t)
    w = min(walls)
    t_end = float(final.touchdown.time_s) if reason == "touchdown" else float("nan")
    print(f"single landing: {reason} at {t_end:.1f} s; first call (compile or cache load + run) {first:.1f} s; "
          f"after: {w:.3f} s wall (best of 3), {t_end / w:,.0f}x real time")
    return w


def batch(built, n: int, repeat: int, label: str = "") -> float:
    """A vmapped batch of ``n`` dispersed landings: the first batch (indices 0 … n−1: compile or
    cache load, and the runs), then ``repeat`` further batches timed (per-landing cost); the
    compile is the difference (an ahead-of-time ``lower().compile()`` would not feed the jit's
    own cache and the first batch would compile again)."""
    import jax

    from lemsim.analysis import montecarlo as mc

    t = time.perf_counter()
    rows = mc.run_indices(built, range(n)).rows
    t_first = time.perf_counter() - t
    walls = []
    for k in range(repeat):
        t = time.perf_counter()
        rows = mc.run_indices(built, range((k + 1) * n, (k + 2) * n)).rows
        walls.append(time.perf_counter() - t)
    w = min(walls) if walls else t_first
    stats = mc.statistics(rows, mc.success_goal(built.config.stop_on_touchdown))
    cores = os.cpu_count() or 1
    tc = f"{t_first - w:.1f} s" if walls else "(needs --repeat ≥ 1)"
    print(f"batch {n:6,d}{label} on {jax.default_backend()}: first batch {t_first:.1f} s, of which compile or cache "
          f"load ≈ {tc} (first − timed); "
          f"timed batch {w:.1f} s = {w / n * 1e3:.2f} ms per landing ({w / n * 1e3 * cores:.1f} ms per landing "
          f"per core over {cores}); end reasons {stats['end_reasons']}")
    return w / n


def end_to_end(scenario: str, runs: int, batch_size: int | None, workers: int | None = None) -> None:
    """``lemsim montecarlo SCENARIO --runs N --no-report`` in a fresh process (import, build,
    compile or cache load, runs, outputs); ``workers``: on a LocalCluster of that many workers."""
    exe = Path(sys.executable).with_name("lemsim")
    cmd = [str(exe)] if exe.is_file() else [sys.executable, "-c", "from lemsim.cli import app; app()"]
    with tempfile.TemporaryDirectory() as out:
        cmd += ["montecarlo", scenario, "--runs", str(runs), "--out", out, "--no-report", "--no-lincov"]
        if batch_size:
            cmd += ["--batch", str(batch_size)]
        if workers:
            cmd += ["--workers", str(workers)]
        t = time.perf_counter()
        res = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, COLUMNS="200"))
        wall = time.perf_counter() - t
    tail = [line for line in res.stdout.splitlines() if "landed within" in line]
    print(f"lemsim montecarlo --runs {runs:,}{'' if not batch_size else f' --batch {batch_size}'}"
          f"{'' if not workers else f' --workers {workers}'} end to end: "
          f"{wall:.1f} s wall ({wall / runs * 1e3:.1f} ms per landing), exit {res.returncode}"
          + (f"; {tail[0].strip()}" if tail else ""))
    if res.returncode:
        print(res.stdout[-2000:], res.stderr[-2000:])


def sensitivity(built, k: int, one_run_s: float, repeat: int = 1) -> None:
    """A K-parameter sensitivity (forward mode through the whole run) against one run: the
    first call (compile or cache load, and the run), then ``repeat`` timed calls."""
    from lemsim.analysis import sensitivity as sens
    from lemsim.sim.scenario import ScenarioError

    names: list[str] = []
    for c in SENSITIVITY_CANDIDATES:
        try:
            names += [w.name for w in sens.parse_wrt(c, built.params, built.state)]
        except ScenarioError:
            continue
    names = names[:k]
    if len(names) < k:
        print(f"sensitivity: only {len(names)} candidate variables in this scenario")
    spec = ",".join(names)
    t = time.perf_counter()
    sens.sensitivity(built, spec)
    first = time.perf_counter() - t
    walls = []
    for _ in range(repeat):
        t = time.perf_counter()
        res = sens.sensitivity(built, spec)
        walls.append(time.perf_counter() - t)
    w = min(walls)
    print(f"sensitivity, {len(names):2d} parameters: first call {first:.1f} s, of which compile or cache load "
          f"≈ {first - w:.1f} s (first − timed); after {w:.2f} s (best of {repeat}) = {w / one_run_s:.1f}x one run "
          f"({one_run_s:.3f} s); end reason {res.end_reason}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default=str(Path(__file__).with_name("descent_dispersed.toml")))
    ap.add_argument("--no-single", action="store_true", help="skip the single landing")
    ap.add_argument("--batches", type=int, nargs="*", default=[100], help="batch sizes (e.g. 100 1000 10000)")
    ap.add_argument("--repeat", type=int, default=1, help="timed batches per size after the first")
    ap.add_argument("--e2e-runs", type=int, default=0, help="lemsim montecarlo --runs N end to end (0: skip)")
    ap.add_argument("--e2e-batch", type=int, default=None, help="its --batch (default: lemsim's)")
    ap.add_argument("--e2e-workers", type=int, default=None, help="its --workers (default: none, in process)")
    ap.add_argument("--sensitivity", type=int, nargs="*", default=[],
                    help="K-parameter sensitivities, one per K (e.g. 1 10 30; the issue's aim is for 30)")
    ap.add_argument("--gpu-batch", type=int, default=None,
                    help="one batch of this size when JAX sees a GPU (default 100,000 there; 0: skip)")
    ap.add_argument("--no-cache", action="store_true", help="disable the persistent compilation cache")
    args = ap.parse_args()

    import jax

    import lemsim  # noqa: F401  (float64, the cache)

    if args.no_cache:
        jax.config.update("jax_enable_compilation_cache", False)
    from lemsim.sim import scenario

    built = scenario.build(scenario.load(args.scenario))
    la = _load()
    print(f"lemsim Monte Carlo benchmark — jax {jax.__version__}, backend {jax.default_backend()}, "
          f"{os.cpu_count()} cores, load average {la[0]:.2f} {la[1]:.2f} {la[2]:.2f}, scenario {built.scenario.name}, "
          f"compilation cache {'off' if args.no_cache else 'on'}")
    print(machine_speed.describe())
    one = single(built) if not args.no_single else None
    for n in args.batches:
        batch(built, n, args.repeat)
    gpu = jax.default_backend() == "gpu"
    n_gpu = args.gpu_batch if args.gpu_batch is not None else (100_000 if gpu else 0)
    if n_gpu:
        if not gpu:
            print(f"--gpu-batch {n_gpu}: JAX sees no GPU (backend {jax.default_backend()}); skipped")
        else:
            per = batch(built, n_gpu, 1, label=" (GPU)")
            print(f"  -> 1,000,000 landings in about {per * 1e6 / 60:.1f} min at this rate (aim ≤ 5 min on one H100)")
    if args.e2e_runs:
        end_to_end(args.scenario, args.e2e_runs, args.e2e_batch, args.e2e_workers)
    if args.sensitivity:
        if one is None:
            one = single(built)
        for k in args.sensitivity:
            sensitivity(built, k, one, args.repeat)
    la = _load()
    print(f"load average at the end {la[0]:.2f} {la[1]:.2f} {la[2]:.2f}")


if __name__ == "__main__":
    main()
