"""Closed-loop descent benchmark: one landing and vmapped batches of dispersed landings.

Prints figures; asserts nothing. Run:  .venv/bin/python benchmarks/bench_descent.py --batches 100
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
import machine_speed  # noqa: E402


def dispersed_batch(p, s0, n: int):
    """The benchmark's batch of ``n`` landings: ``(params, state, batched leaves)`` with the initial
    body rate and the LGC's landing-site radius dispersed, the undispersed parameters shared."""
    import jax
    import jax.numpy as jnp

    from lemsim.pytree import replace
    from lemsim.sim.run import split_batch

    k = jnp.arange(n, dtype=jnp.float64)
    pb = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), p)
    sb = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), s0)
    lem = replace(sb.lem, omega_body_radps=sb.lem.omega_body_radps.at[:, 1].add(1e-4 * (k % 9 - 4)))
    nav = replace(pb.lgc.nav, site_radius_m=pb.lgc.nav.site_radius_m + (k % 5 - 2.0))
    pb, sb = replace(pb, lgc=replace(pb.lgc, nav=nav)), replace(sb, lem=lem)
    pb, batched = split_batch(pb)               # the undispersed leaves shared
    return pb, replace(sb, frame=s0.frame), batched


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--batches", type=int, nargs="*", default=[100])
    ap.add_argument("--scenario", default="descent", help="built-in scenario (descent, descent-flown)")
    ap.add_argument("--repeats", type=int, default=1, help="runs of each compiled batch (the fastest is printed)")
    ap.add_argument("--no-single", action="store_true", help="skip the single landing (batches only)")
    args = ap.parse_args()

    import jax
    import numpy as np

    from lemsim.sim import scenario
    from lemsim.sim.run import RunConfig, batch_chunk_function, chunk_function, run
    from lemsim.sim.state import Inputs

    built = scenario.build(scenario.load(args.scenario))
    p, s0 = built.params, built.state
    fpr = 200                                   # 10 s records
    rpc = 10
    cfg = RunConfig(frames_per_record=fpr, records_per_chunk=rpc, duration_s=1000.0)
    print(f"lemsim descent benchmark — jax {jax.__version__}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}")
    print(machine_speed.describe())
    if not args.no_single:
        fn = chunk_function(fpr, rpc)
        t = time.perf_counter()
        fn.lower(p, s0, Inputs.none()).compile()
        print(f"compile (one chunk function): {time.perf_counter() - t:.2f} s")
        run(p, s0, cfg)
        walls = []
        for _ in range(3):
            t = time.perf_counter()
            final, reason, tel = run(p, s0, cfg)
            walls.append(time.perf_counter() - t)
        w = min(walls)
        t_land = float(final.touchdown.time_s)
        print(f"single landing: {reason} at {t_land:.0f} s, {w:.3f} s wall, {t_land / w:,.0f}x real time")

    for n in args.batches:
        pb, sb, batched = dispersed_batch(p, s0, n)
        records = 80                                             # 800 s: past every touchdown
        bfn = batch_chunk_function(fpr, records, batched)
        t = time.perf_counter()
        compiled = bfn.lower(pb, sb, Inputs.none()).compile()
        tc = time.perf_counter() - t
        wbs, cpus = [], []
        for _ in range(max(args.repeats, 1)):
            t, c = time.perf_counter(), time.process_time()
            st, tl = compiled(pb, sb, Inputs.none())
            jax.block_until_ready(tl)
            wbs.append(time.perf_counter() - t)
            cpus.append(time.process_time() - c)
        wb, cb = min(wbs), min(cpus)
        td = np.asarray(st.touchdown.time_s)
        landed = np.isfinite(td)
        print(f"batch {n:5d}: compile {tc:.1f} s, {wb:.1f} s wall, {wb / n * 1e3:.1f} ms per landing, "
              f"{np.nansum(td) / wb:,.0f}x real time over {os.cpu_count()} cores "
              f"({np.nanmean(td) / wb * n / os.cpu_count():,.0f}x per core); {landed.sum()}/{n} landed; "
              f"CPU {cb:.1f} s, {cb / n * 1e3:.1f} CPU ms per landing; load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    sys.exit(main())
