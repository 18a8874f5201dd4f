"""Where a vmapped batch's frame time goes: a per-thunk profile of the compiled batch chunk.

Compiles the batch chunk ``bench_descent.py`` runs (``run.batch_chunk_function`` over the
default ``descent`` with the same dispersion), runs ``--records`` records of 200 frames under
``jax.profiler`` (XLA CPU records one trace event per thunk), and prints the thunks' time
summed by the source line of the HLO instruction (the ``lax.cond`` branch or the operation that
made it), the share of the conditionals' branches, and the costliest single thunks with the
transcendental operations in their fusion. Prints figures; asserts nothing. Run:

    PYTHONPATH=src .venv/bin/python benchmarks/profile_batch.py [--batch 100] [--records 2] [--top 40]

Tracing adds a little time to every thunk: the shares, not the total, are the figures.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import re
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(__file__))
from bench_descent import dispersed_batch  # noqa: E402
from count_thunks import FREE, _called, branches, parse_hlo  # noqa: E402

TRANSCENDENTAL = ("sine", "cosine", "exponential", "log", "atan2", "sqrt", "rsqrt", "power", "tan",
                  "tanh", "divide", "exponential-minus-one", "log-plus-one", "cbrt", "erf")


def hlo_index(text: str):
    """(instruction name -> (computation, opcode, source label, line)), computations, source)."""
    comps, source = parse_hlo(text)
    index = {}
    for cname, body in comps.items():
        for name, op, line in body:
            m = re.search(r"stack_frame_id=(\d+)", line)
            index[name] = (cname, op, source(int(m.group(1))) if m else "?", line)
    return index, comps


def heavy_ops(comps, line: str) -> str:
    """The transcendental operations (and divides) inside a fusion, counted by opcode."""
    c = collections.Counter()
    for sub in _called(line, "calls"):
        for _, op, _ in comps.get(sub, []):
            if op in TRANSCENDENTAL:
                c[op] += 1
    return ", ".join(f"{k} {v}" for k, v in c.most_common())


def branch_owner(comps):
    """computation name -> the source label of the conditional whose branch it is (innermost)."""
    owner = {}
    for body in comps.values():
        for _, op, line in body:
            if op == "conditional":
                m = re.search(r"stack_frame_id=(\d+)", line)
                for b in branches(line):
                    owner[b] = m.group(1) if m else "?"
    return owner


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=100)
    ap.add_argument("--records", type=int, default=2, help="10-s records profiled (200 frames each)")
    ap.add_argument("--skip", type=int, default=0, help="records flown before the profiled ones")
    ap.add_argument("--top", type=int, default=40)
    ap.add_argument("--hlo", help="also write the optimized HLO text here")
    args = ap.parse_args()

    import jax

    from lemsim.sim import scenario
    from lemsim.sim.run import batch_chunk_function
    from lemsim.sim.state import Inputs

    built = scenario.build(scenario.load("descent"))
    p, s0 = built.params, built.state
    n = args.batch
    pb, sb, batched = dispersed_batch(p, s0, n)          # bench_descent's batch
    fn = batch_chunk_function(200, args.records, batched)
    t = time.perf_counter()
    compiled = fn.lower(pb, sb, Inputs.none()).compile()
    print(f"batch {n}, {args.records} records of 200 frames: compile {time.perf_counter() - t:.1f} s")
    text = compiled.as_text()
    if args.hlo:
        with open(args.hlo, "w") as f:
            f.write(text)
    if args.skip:
        skip = batch_chunk_function(200, args.skip, batched)
        sb, _ = skip(pb, sb, Inputs.none())
    jax.block_until_ready(compiled(pb, sb, Inputs.none()))
    t = time.perf_counter()
    jax.block_until_ready(compiled(pb, sb, Inputs.none()))
    wall = time.perf_counter() - t
    frames = 200 * args.records
    print(f"untraced: {wall:.3f} s, {wall / frames * 1e6:.0f} µs per frame, "
          f"{wall / frames * 1e6 / n:.2f} µs per frame per member")

    logdir = tempfile.mkdtemp(prefix="lemsim-prof-")
    jax.profiler.start_trace(logdir)
    jax.block_until_ready(compiled(pb, sb, Inputs.none()))
    jax.profiler.stop_trace()
    path, = glob.glob(os.path.join(logdir, "**", "*.trace.json.gz"), recursive=True)
    events = [e for e in json.load(gzip.open(path))["traceEvents"] if e.get("ph") == "X"]

    index, comps = hlo_index(text)
    owner = branch_owner(comps)
    _, source = parse_hlo(text)
    per_thunk = collections.defaultdict(lambda: [0.0, 0])
    for e in events:
        name = e.get("name", "")
        if name in index and index[name][1] not in FREE:
            per_thunk[name][0] += e["dur"]
            per_thunk[name][1] += 1
    # leaf time: thunks that are not themselves containers (while / conditional / call)
    leaf = {k_: v for k_, v in per_thunk.items() if index[k_][1] not in ("while", "conditional", "call")}
    total = sum(v[0] for v in leaf.values())
    print(f"traced thunk time (leaf thunks): {total / 1e6:.3f} s, {total / frames:.0f} µs per frame, "
          f"{sum(v[1] for v in leaf.values()) / frames:.0f} thunks per frame\n")

    def branch_label(comp: str) -> str:
        sid = owner.get(comp)
        if sid is None:
            return "frame body"
        return "branch of " + (source(int(sid)) if sid != "?" else "?")

    by_branch = collections.defaultdict(lambda: [0.0, 0])
    for k_, (us, cnt) in leaf.items():
        comp = index[k_][0]
        by_branch[branch_label(comp)][0] += us
        by_branch[branch_label(comp)][1] += cnt
    print("| where (innermost conditional branch) | µs per frame | share | thunks run per frame |")
    print("|---|---|---|---|")
    for lab, (us, cnt) in sorted(by_branch.items(), key=lambda x: -x[1][0]):
        print(f"| {lab} | {us / frames:.1f} | {us / total:.1%} | {cnt / frames:.1f} |")

    by_src = collections.defaultdict(lambda: [0.0, 0, collections.Counter()])
    for k_, (us, cnt) in leaf.items():
        _, op, src, _ = index[k_]
        by_src[src][0] += us
        by_src[src][1] += cnt
        by_src[src][2][op] += 1
    print(f"\n| source line of the operation (top {args.top}) | µs per frame | share | runs per frame | thunks |")
    print("|---|---|---|---|---|")
    for src, (us, cnt, ops) in sorted(by_src.items(), key=lambda x: -x[1][0])[:args.top]:
        print(f"| {src} | {us / frames:.1f} | {us / total:.1%} | {cnt / frames:.2f} | "
              f"{', '.join(f'{o} {c}' for o, c in ops.most_common())} |")

    print(f"\n| thunk (top {args.top}) | op | source | µs per run | runs per frame | share | heavy ops |")
    print("|---|---|---|---|---|---|---|")
    for k_, (us, cnt) in sorted(leaf.items(), key=lambda x: -x[1][0])[:args.top]:
        _, op, src, line = index[k_]
        print(f"| {k_} | {op} | {src} | {us / cnt:.1f} | {cnt / frames:.3f} | {us / total:.1%} | "
              f"{heavy_ops(comps, line) if op == 'fusion' else ''} |")


if __name__ == "__main__":
    sys.exit(main())
