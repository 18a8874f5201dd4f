"""Operation (thunk) count of one compiled frame: a load-independent measure of the core's cost.

XLA CPU runs a compiled loop body as a sequence of thunks, one per top-level instruction of the
optimized HLO that does work (fusion, copy, dot, conditional, while, custom call …; parameters,
constants, tuples, get-tuple-element and bitcasts are free). A frame's wall time is roughly the
number of thunks it runs times 70–80 ns (docs/performance.md), so the count is what a change to
the step moves, whatever the machine's load.

The script compiles the chunk a run uses (``sim.run.chunk_function(FRAMES, 1)``: one telemetry
record of FRAMES base frames), finds the while loop over the frames in ``compiled.as_text()``
(the one of FRAMES trips, or the one with the largest body where the frame count is an
argument) and prints: the loop body's instructions by opcode (the part every frame
runs), and for each conditional in the body the thunks of each branch (nested conditionals
counted at their largest branch, nested loops times their trip count), labelled by the source
line of the ``lax.cond``/``lax.switch`` that made it. With ``--batch N`` it counts the vmapped
batch chunk instead (``run.batch_chunk_function`` with the scenario's parameters shared, as
``run_batch`` does for an undispersed batch). Prints figures; asserts nothing. Run:

    PYTHONPATH=src .venv/bin/python benchmarks/count_thunks.py [--scenario descent] [--batch 8]
"""

from __future__ import annotations

import argparse
import collections
import re
import sys

FREE = {"parameter", "constant", "get-tuple-element", "tuple", "bitcast", "after-all"}

_COMP = re.compile(r"^(?:ENTRY )?%(\S+) .*\{\s*$")
_INSTR = re.compile(r"^\s+(?:ROOT )?%(\S+) = .*?([a-z][a-z0-9\-]*)\(")


def parse_hlo(text: str):
    """(computations: name -> list of (instr name, opcode, line), stack frames -> source label)."""
    comps: dict[str, list] = {}
    files, funcs, locs, frames = {}, {}, {}, {}
    section = None
    cur = None
    for line in text.splitlines():
        if line in ("FileNames", "FunctionNames", "FileLocations", "StackFrames"):
            section = line
            continue
        if section and line and line[0].isdigit():
            k, rest = line.split(" ", 1)
            k = int(k)
            if section == "FileNames":
                files[k] = rest.strip('"')
            elif section == "FunctionNames":
                funcs[k] = rest.strip('"')
            elif section == "FileLocations":
                d = dict(re.findall(r"(\w+)=(\d+)", rest))
                locs[k] = (int(d["file_name_id"]), int(d["function_name_id"]), int(d["line"]))
            else:
                d = dict(re.findall(r"(\w+)=(\d+)", rest))
                frames[k] = (int(d["file_location_id"]), int(d["parent_frame_id"]))
            continue
        if not line:
            section = None
            continue
        m = _COMP.match(line)
        if m and not line.startswith(" "):
            cur = comps.setdefault(m.group(1), [])
            continue
        if line.startswith("}"):
            cur = None
            continue
        if cur is not None:
            mi = _INSTR.match(line)
            if mi:
                cur.append((mi.group(1), mi.group(2), line))

    def source(frame_id: int) -> str:
        """The innermost lemsim source line (outside sim/run.py's scan) of a stack frame."""
        seen = set()
        while frame_id in frames and frame_id not in seen:
            seen.add(frame_id)
            loc, parent = frames[frame_id]
            f, fn, ln = locs[loc]
            path = files[f]
            if "/lemsim/" in path and not path.endswith("sim/run.py"):
                return f"{path.split('/lemsim/')[1]}:{ln} {funcs[fn]}"
            if parent == frame_id:
                break
            frame_id = parent
        return "?"

    return comps, source


def _called(line: str, key: str) -> list[str]:
    m = re.search(key + r"=\{([^}]*)\}", line)
    if m:
        return [c.strip().lstrip("%") for c in m.group(1).split(",")]
    m = re.search(key + r"=%([^\s,]+)", line)
    return [m.group(1)] if m else []


def branches(line: str) -> list[str]:
    b = _called(line, "branch_computations")
    return b or _called(line, "true_computation") + _called(line, "false_computation")


def trip_count(line: str) -> int | None:
    m = re.search(r'"known_trip_count":\{"n":"(\d+)"\}', line)
    return int(m.group(1)) if m else None


def thunks(comps, name: str) -> int:
    """Thunks one execution of a computation runs (conditionals at their largest branch)."""
    n = 0
    for _, op, line in comps[name]:
        if op in FREE:
            continue
        n += 1
        if op == "conditional":
            n += max(thunks(comps, b) for b in branches(line))
        elif op == "while":
            body = _called(line, "body")[0]
            cond = _called(line, "condition")[0]
            n += (trip_count(line) or 1) * (thunks(comps, body) + thunks(comps, cond))
        elif op == "call":
            n += sum(thunks(comps, c) for c in _called(line, "to_apply"))
    return n


def frame_table(text: str, frames: int | None = None, between: bool = False):
    """(opcode counts of the frame loop's body, [(source, thunks per branch)] of its conditionals,
    calls and loops). The frame loop is the while loop of ``frames`` trips or, where the count is
    an argument (``sim.run._record_chunk``'s loop) and so unknown, the while loop with the largest
    body: with an LGC, ``sim.step.advance``'s segment loop, whose body is the LGC's sampling stage
    and the loop over the segment's frames. ``between``: the body of that inner loop instead (the
    rest of each frame, ``sim.step.frame_rest``)."""
    comps, source = parse_hlo(text)
    loops = [(name, line) for body in comps.values() for name, op, line in body if op == "while"]
    fixed = [x for x in loops if frames is not None and trip_count(x[1]) == frames]
    if len(fixed) == 1:
        _, line = fixed[0]
    elif loops:
        _, line = max(loops, key=lambda x: len(comps[_called(x[1], "body")[0]]))
    else:
        raise SystemExit("no while loop in the compiled chunk")
    body = _called(line, "body")[0]
    if between:
        inner = [ln for _, op, ln in comps[body] if op == "while"]
        if not inner:
            return None
        body = _called(max(inner, key=lambda ln: len(comps[_called(ln, "body")[0]])), "body")[0]
    ops = collections.Counter(op for _, op, _ in comps[body] if op not in FREE)
    conds = []
    for _, op, ln in comps[body]:
        if op == "conditional":
            m = re.search(r"stack_frame_id=(\d+)", ln)
            where = source(int(m.group(1))) if m else "?"
            conds.append((where, [thunks(comps, b) for b in branches(ln)]))
        elif op in ("while", "call"):
            m = re.search(r"stack_frame_id=(\d+)", ln)
            where = source(int(m.group(1))) if m else "?"
            if op == "while":
                conds.append((f"loop ×{trip_count(ln)} at {where}", [thunks(comps, _called(ln, "body")[0])]))
            else:
                conds.append((f"call at {where}", [sum(thunks(comps, c) for c in _called(ln, "to_apply"))]))
    return ops, conds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="descent", help="built-in scenario or TOML file")
    ap.add_argument("--frames", type=int, default=200, help="base frames per record (the counted loop)")
    ap.add_argument("--batch", type=int, default=0, help="count the vmapped chunk of a batch this size")
    ap.add_argument("--jvp", type=int, default=0,
                    help="count the sensitivity's jvp chunk (analysis.sensitivity) for this many directions "
                         "(the first K of bench_montecarlo.SENSITIVITY_CANDIDATES)")
    ap.add_argument("--event-rows", type=int, default=0,
                    help="add this many timed event rows (RCS jets off, as bench_events.py) and two "
                         "conditional ones to the scenario")
    ap.add_argument("--hlo", help="also write the optimized HLO text here")
    ap.add_argument("--from-hlo", help="count a saved HLO text (from --hlo) instead of compiling")
    args = ap.parse_args()
    if args.from_hlo:
        with open(args.from_hlo) as f:
            print_tables(f.read(), args.frames)
        return

    import time

    import jax
    import jax.numpy as jnp

    from lemsim.pytree import replace
    from lemsim.sim import scenario
    from lemsim.sim.run import batch_chunk_function, chunk_function, split_batch
    from lemsim.sim.state import Inputs

    scn = scenario.load(args.scenario)
    if args.event_rows:
        data = scn.model_dump()
        data["events"] = (
            [{"at_s": 1000.0 + i, "set": {f"propulsion.rcs_jet_enabled[{i % 16}]": 0.0}}
             for i in range(args.event_rows)]
            + [{"when": "lgc.altitude_m < 10", "set": {"lgc.lr_enabled": 0.0}},
               {"when": "true.altitude_m < 1", "repeat": "while", "crew": {"rod_mode": 1.0}}])
        scn = scenario.parse(data)
    built = scenario.build(scn)
    p, s = built.params, built.state
    t0 = time.perf_counter()
    if args.jvp:
        compiled = _jvp_compiled(built, args.jvp, args.frames)
    elif args.batch:
        n = args.batch
        pb = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), p)
        sb = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), s)
        pb, batched = split_batch(pb)
        sb = replace(sb, frame=s.frame)                 # the frame counter is shared
        compiled = batch_chunk_function(args.frames, 1, batched).lower(pb, sb, Inputs.none()).compile()
    else:
        compiled = chunk_function(args.frames, 1).lower(p, s, Inputs.none()).compile()
    tc = time.perf_counter() - t0
    text = compiled.as_text()
    if args.hlo:
        with open(args.hlo, "w") as f:
            f.write(text)
    what = f"batch {args.batch}" if args.batch else "single run"
    if args.jvp:
        what = f"sensitivity jvp chunk, {args.jvp} directions"
    if args.event_rows:
        what += f", {args.event_rows} + 2 event rows"
    print(f"thunks of one frame — scenario {args.scenario}, {what}, chunk_function({args.frames}, 1), "
          f"jax {jax.__version__} (lower + compile {tc:.1f} s)")
    print_tables(text, args.frames)


def print_tables(text: str, frames: int) -> None:
    """The frame loop's table and, with an LGC, that of the frames between its samples."""
    inner = frame_table(text, frames, between=True)
    if inner is not None:
        print("\na segment (sim.step.advance): the LGC's sampling stage, a real branch in its sampling "
              "frames, then the loop over the segment's frames:")
    print_table(*frame_table(text, frames))
    if inner is not None:
        print("\na frame of the segment (sim.step.frame_rest; the stage's branch runs in 1 frame of 40):")
        print_table(*inner)


def _jvp_compiled(built, k: int, frames: int):
    """The compiled jvp chunk of ``lemsim sensitivity`` (one record of ``frames`` frames) for the
    first ``k`` variables of the Monte Carlo benchmark's candidates."""
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from bench_montecarlo import SENSITIVITY_CANDIDATES

    from lemsim.analysis import sensitivity as sens
    from lemsim.sim.run import stops_of
    from lemsim.sim.scenario import ScenarioError

    p, s = built.params, built.state
    wrt = []
    for c in SENSITIVITY_CANDIDATES:
        try:
            wrt += sens.parse_wrt(c, p, s)
        except ScenarioError:
            continue
    wrt = wrt[:k]
    pf, pi, p_def, p_mask, sf, si, s_def, s_mask, p_diff, s_diff = sens.tangent_sets(p, s, wrt)
    print(f"tangents on {sum(p_diff)} of {len(p_diff)} float parameter leaves, {sum(s_diff)} of {len(s_diff)} "
          "float state leaves")
    fn = sens._jvp_chunk_fn(frames, 1, p_def, p_mask, s_def, s_mask, p_diff, s_diff)
    return fn.lower(pf, pi, sf, si, stops_of(built.config), sens._pick(sens._tangents(p, wrt, "params"), p_diff),
                    sens._pick(sens._tangents(s, wrt, "state"), s_diff)).compile()


def print_table(ops, conds) -> None:
    body = sum(ops.values())
    print(f"\nloop body without its branches: {body} thunks")
    print("  " + ", ".join(f"{k} {v}" for k, v in ops.most_common()))
    print("\n| conditional (source of the lax.cond), call or loop | thunks per branch |")
    print("|---|---|")
    for where, b in conds:
        print(f"| {where} | {' / '.join(f'{x:,}' for x in b)} |")


if __name__ == "__main__":
    sys.exit(main())
