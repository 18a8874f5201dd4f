"""The arithmetic of one frame, and what the speed aims of issue 15 ask of the machine.

Part 1 counts the work of ``sim.step.step`` from its jaxpr (machine-independent): floating-point
operations (elementwise arithmetic, comparisons and selects one per element, a ``dot_general``
2·m·n·k, a reduction one per input element) and transcendental functions (sin, cos, atan2, exp,
log, sqrt, pow …) separately; data movement (broadcasts, slices, gathers, concatenations,
converts) counts nothing. The part every frame runs is printed apart from each ``lax.cond``'s
branches (nested conditionals inside their parent), and the frame's average weights each branch
by how often it runs in the scenario: the LGC's 2-s cycle and the sensor and crew stages at its
sampling frames, the DAP every ``dap.cycle_s``, the guidance's initialisation never, the law's,
the DOI and ascent programs' and the IMU noise's branches as the parameters choose; any other
conditional at its larger branch (an upper bound for it). ``--hlo FILE`` counts the same in the
compiled chunk (``count_thunks.py --hlo FILE``), after XLA's common-subexpression elimination.

Part 2 (``--machine``) measures what XLA CPU reaches on this machine with lemsim's flags
(``--xla_cpu_max_isa=AVX``, elemental emitters): multiply-adds in one fusion over a batch, as
eight independent chains (the best case: no dependency waits) and as one dependent chain, and the
cost of a thunk (a loop of 100 chained 3×3 matrix products). It then prints the rate each aim
needs: ≤ 12 ms per landing per core in batches, ≤ 0.25 s for one landing.

Prints figures; asserts nothing. Run:

    PYTHONPATH=src .venv/bin/python benchmarks/frame_arithmetic.py [--scenario descent] [--machine]
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time

sys.path.insert(0, os.path.dirname(__file__))
from count_thunks import FREE, _called, branches, parse_hlo  # noqa: E402

TRANSCENDENTAL = {"sin", "cos", "tan", "exp", "exp2", "log", "log1p", "expm1", "atan2", "asin", "acos",
                  "atan", "sqrt", "rsqrt", "cbrt", "pow", "tanh", "logistic", "erf", "erf_inv", "sinh",
                  "cosh", "asinh", "acosh", "atanh", "integer_pow"}
MOVEMENT = {"broadcast_in_dim", "reshape", "squeeze", "expand_dims", "slice", "dynamic_slice",
            "dynamic_update_slice", "concatenate", "gather", "scatter", "transpose", "convert_element_type",
            "copy", "copy_p", "iota", "rev", "pad", "stop_gradient", "bitcast_convert_type", "random_bits",
            "random_wrap", "random_unwrap", "random_seed", "threefry2x32", "device_put", "split",
            "optimization_barrier"}
REDUCTIONS = {"reduce_sum", "reduce_max", "reduce_min", "reduce_prod", "argmax", "argmin", "reduce_and",
              "reduce_or", "cumsum", "cumprod", "cummax", "cummin"}


class Node:
    """A jaxpr's own work (outside its conditionals' branches) and its conditionals."""

    def __init__(self):
        self.flops = 0
        self.trans = 0
        self.conds: list[tuple[str, list[Node]]] = []

    def total(self, weight) -> tuple[float, float]:
        """(flops, transcendentals) per execution, each conditional weighted by ``weight(source,
        branches)`` -> one weight per branch."""
        f, t = float(self.flops), float(self.trans)
        for src, branches in self.conds:
            for w, b in zip(weight(src, [b.total(weight)[0] for b in branches]), branches):
                bf, bt = b.total(weight)
                f += w * bf
                t += w * bt
        return f, t


def _numel(v) -> int:
    shape = getattr(v.aval, "shape", ())
    return int(math.prod(shape))


def _source(eqn) -> str:
    tb = eqn.source_info.traceback
    for fr in (tb.frames if tb is not None else []):
        if "/lemsim/" in fr.file_name and not fr.file_name.endswith("sim/run.py"):
            return f"{fr.file_name.split('/lemsim/')[1]}:{fr.line_num}"
    return "?"


def count(jaxpr) -> Node:
    """The work of a (open) jaxpr, loops times their trip count where it is static."""
    from jax.extend import core as jcore

    node = Node()
    for e in jaxpr.eqns:
        name = e.primitive.name
        if name == "cond":
            node.conds.append((_source(e), [count(b.jaxpr) for b in e.params["branches"]]))
            continue
        if name in ("while", "scan"):
            body = count(e.params["body_jaxpr" if name == "while" else "jaxpr"].jaxpr)
            n = e.params.get("length", 1)
            node.flops += n * body.flops
            node.trans += n * body.trans
            node.conds += body.conds * n
            continue
        subs = [v for v in e.params.values() if isinstance(v, (jcore.ClosedJaxpr, jcore.Jaxpr))]
        if subs:                                  # pjit, custom_jvp_call, custom_vjp_call, remat …
            sub = count(subs[0].jaxpr if isinstance(subs[0], jcore.ClosedJaxpr) else subs[0])
            node.flops += sub.flops
            node.trans += sub.trans
            node.conds += sub.conds
            continue
        if name in MOVEMENT:
            continue
        out = sum(_numel(v) for v in e.outvars)
        if name == "dot_general":
            (lc, _), _ = e.params["dimension_numbers"]
            node.flops += 2 * out * math.prod(e.invars[0].aval.shape[i] for i in lc)
        elif name in REDUCTIONS:
            node.flops += sum(_numel(v) for v in e.invars)
        elif name in TRANSCENDENTAL:
            node.trans += out
        else:
            node.flops += out
    return node


_SHAPE = re.compile(r"= \(?[a-z]+[0-9]*\[([0-9,]*)\]")
HLO_TRANSCENDENTAL = {"sine", "cosine", "tan", "exponential", "log", "atan2", "sqrt", "rsqrt", "power", "tanh",
                      "cbrt", "exponential-minus-one", "log-plus-one", "erf", "logistic"}
HLO_MOVEMENT = FREE | {"broadcast", "reshape", "slice", "dynamic-slice", "dynamic-update-slice", "concatenate",
                       "gather", "scatter", "transpose", "convert", "copy", "iota", "reverse", "pad",
                       "bitcast-convert", "copy-start", "copy-done", "rng-bit-generator", "custom-call",
                       "partition-id", "replica-id"}


def _dims(line: str) -> list[int]:
    m = _SHAPE.search(line)
    return [int(d) for d in m.group(1).split(",") if d] if m else []


def hlo_body_work(text: str, weight):
    """(flops, transcendentals, [(source, [(flops, transcendentals) per branch])]) of the frame
    loop's body in a compiled chunk's HLO text (``count_thunks.py --hlo``): what XLA runs after
    its common-subexpression elimination and fusion (a fusion's duplicated producers count as
    often as they run). A branch's own conditionals count at ``weight(source, sizes)``."""
    comps, source = parse_hlo(text)
    shapes = {name: _dims(line) for body in comps.values() for name, _, line in body}

    def work(cname):
        f = t = 0
        for _, op, line in comps[cname]:
            if op in ("fusion", "call"):
                for c in _called(line, "calls") + _called(line, "to_apply"):
                    a, b = work(c)
                    f, t = f + a, t + b
            elif op == "conditional":
                br = [work(b) for b in branches(line)]
                m = re.search(r"stack_frame_id=(\d+)", line)
                w = weight(source(int(m.group(1))) if m else "?", [x[0] for x in br])
                f += sum(x * a for x, (a, _) in zip(w, br))
                t += sum(x * b for x, (_, b) in zip(w, br))
            elif op == "while" or op in HLO_MOVEMENT:
                continue
            elif op == "dot":
                lhs = re.search(r"dot\(%?([^\s,)]+)", line).group(1)
                lc = re.search(r"lhs_contracting_dims=\{([0-9,]*)\}", line)
                k = math.prod(shapes.get(lhs, [1])[int(i)] for i in lc.group(1).split(",") if i) if lc else 1
                f += 2 * math.prod(_dims(line)) * k
            elif op in ("reduce", "reduce-window"):
                arg = re.search(r"reduce(?:-window)?\(%?([^\s,)]+)", line).group(1)
                f += math.prod(shapes.get(arg, [1]))
            elif op in HLO_TRANSCENDENTAL:
                t += math.prod(_dims(line))
            else:
                f += math.prod(_dims(line))
        return f, t

    loops = [(n, line) for body in comps.values() for n, op, line in body if op == "while"]
    _, wline = max(loops, key=lambda x: len(comps[_called(x[1], "body")[0]]))
    body = _called(wline, "body")[0]
    conds = []
    for _, op, line in comps[body]:
        if op == "conditional":
            m = re.search(r"stack_frame_id=(\d+)", line)
            conds.append((source(int(m.group(1))) if m else "?", [work(b) for b in branches(line)]))
    comps["__own__"] = [x for x in comps[body] if x[1] != "conditional"]   # the body without its branches
    f, t = work("__own__")
    return f, t, conds


def _conds(fn, calling: str = "") -> list[str]:
    """The sources (``file:line`` under ``lemsim/``, as the jaxpr's and the HLO's source labels
    name them) of the ``lax.cond`` calls in ``fn``'s body (those whose line names ``calling``), in
    order."""
    import inspect

    lines, start = inspect.getsourcelines(fn)
    path = inspect.getsourcefile(fn).replace(os.sep, "/").split("/lemsim/")[-1]
    return [f"{path}:{start + i}" for i, ln in enumerate(lines) if "lax.cond(" in ln and calling in ln]


def frame_weights(built):
    """weight(source, branches) for the scenario: how often each branch of a conditional runs."""
    import numpy as np

    from lemsim.lgc.computer import lgc_period_frames

    p = built.params
    lgc_every = int(lgc_period_frames(float(p.dt_s))) if p.lgc is not None else 1
    dap_every = max(int(round(float(p.lgc.dap.cycle_s) / float(p.dt_s))), 1) if p.lgc is not None else 1
    law = int(float(p.lgc.guidance_law) > 0.5) if p.lgc is not None else 0
    doi = p.lgc is not None and 0.5 < float(p.lgc.program) < 1.5
    ascent = p.lgc is not None and float(p.lgc.program) > 1.5     # ascent, rendezvous (from lift-off)
    noise = bool(np.any(np.asarray(p.imu.gyro.angle_random_walk_rad_per_rts) != 0.0)
                 | np.any(np.asarray(p.imu.accel.velocity_random_walk_mps_per_rts) != 0.0))
    from lemsim.lgc import computer, descent_flown
    from lemsim.pgns import imu
    from lemsim.sim import sensors, step

    after = _conds(computer.lgc_after_cycle)           # the DOI program, the ascent program, the DAP
    # source of the conditional (file:line) -> its working branch runs every N frames of its caller
    periodic = {k: lgc_every for k in _conds(step.lgc_sampling) + _conds(step.frame_rest)
                + _conds(sensors.landing_radar_read)}
    periodic[after[2]] = dap_every
    rare = tuple(_conds(computer._lgc_cycle, "_initialize"))  # the guidance's (re)initialisation: PDI, throttle-up
    by_law = tuple(_conds(descent_flown.select_cycle))  # the law's branch (false: seed)
    flagged = ((after[0], doi), (after[1], ascent), (_conds(imu._noise)[0], noise))

    def weight(src, sizes):
        """Weights of a conditional's branches (false first), from its source and branch sizes."""
        for key, every in periodic.items():
            if src.startswith(key) and len(sizes) == 2:
                return [1.0 - 1.0 / every, 1.0 / every]    # idle, working branch
        if src.startswith(rare) and len(sizes) == 2:
            return [1.0, 0.0]
        if src.startswith(by_law):
            return [1.0 - law, float(law)]
        for key, on in flagged:
            if src.startswith(key) and len(sizes) == 2:  # the DOI and ascent frames, the IMU noise draws
                return [0.0, 1.0] if on else [1.0, 0.0]
        big = max(range(len(sizes)), key=lambda i: sizes[i])
        return [1.0 if i == big else 0.0 for i in range(len(sizes))]

    return weight, lgc_every, dap_every


def arithmetic(scenario_name: str):
    import jax

    from lemsim.sim import scenario
    from lemsim.sim.state import Inputs
    from lemsim.sim.step import step

    built = scenario.build(scenario.load(scenario_name))
    root = count(jax.make_jaxpr(step)(built.params, built.state, Inputs.none()).jaxpr)
    weight, lgc_every, dap_every = frame_weights(built)
    print(f"scenario {scenario_name}: dt {float(built.params.dt_s)} s, LGC cycle every {lgc_every} frames, "
          f"DAP every {dap_every}")
    print(f"every frame (outside the conditionals): {root.flops:,} flops, {root.trans:,} transcendentals")
    print("| conditional | branches: flops + transcendentals (nested conditionals included at their weights) | weights |")
    print("|---|---|---|")
    for src, branches in root.conds:
        tot = [b.total(weight) for b in branches]
        w = weight(src, [x[0] for x in tot])
        print(f"| {src} | " + " / ".join(f"{f:,.0f} + {t:,.0f}" for f, t in tot)
              + " | " + " / ".join(f"{x:.3f}" for x in w) + " |")
    f, t = root.total(weight)
    print(f"frame average: {f:,.0f} flops + {t:,.0f} transcendentals")
    return root.flops, root.trans, f, t, weight


def compiled_arithmetic(path: str, weight):
    """The same from the compiled chunk's HLO (``count_thunks.py --hlo FILE``)."""
    with open(path) as fh:
        own_f, own_t, conds = hlo_body_work(fh.read(), weight)
    print(f"\ncompiled ({path}): every frame {own_f:,} flops, {own_t:,} transcendentals")
    f, t = float(own_f), float(own_t)
    for src, br in conds:
        w = weight(src, [x[0] for x in br])
        print(f"  {src}: " + " / ".join(f"{a:,.0f} + {b:,.0f}" for a, b in br) + "  weights "
              + " / ".join(f"{x:.3f}" for x in w))
        f += sum(x * a for x, (a, _) in zip(w, br))
        t += sum(x * b for x, (_, b) in zip(w, br))
    print(f"compiled frame average: {f:,.0f} flops + {t:,.0f} transcendentals")
    return own_f, own_t, f, t


def _best(fn, *args, repeats=5):
    import jax

    c = jax.jit(fn).lower(*args).compile()
    jax.block_until_ready(c(*args))
    best = (math.inf, math.inf)
    for _ in range(repeats):
        t, cpu = time.perf_counter(), time.process_time()
        jax.block_until_ready(c(*args))
        best = min(best, (time.perf_counter() - t, time.process_time() - cpu))
    return best                                   # (wall, CPU of all threads) of the fastest run


def machine():
    """(best elementwise Gflop/s per core, dependent-chain Gflop/s per core, ns per thunk) of XLA CPU here."""
    import jax
    import jax.numpy as jnp

    rates = {}
    for n in (100, 1000, 10000):
        trips = max(int(4e8 / (64 * n)), 1)

        def indep(xs, trips=trips):
            def body(i, xs):
                for _ in range(4):
                    xs = tuple(x * 0.999999 + 1e-7 for x in xs)
                return xs
            return jax.lax.fori_loop(0, trips, body, xs)

        def chain(x, y, trips=trips):
            def body(i, c):
                x, y = c
                for _ in range(16):
                    x = x * 0.999999 + y * 1e-7
                    y = y * 0.999999 - x * 1e-7
                return x, y
            return jax.lax.fori_loop(0, trips // 2, body, (x, y))

        xs = tuple(jnp.linspace(0.1, 1.0, n) + k for k in range(8))
        (w_i, c_i), (w_c, c_c) = _best(indep, xs), _best(chain, xs[0], xs[1])
        # per core: the flops over the CPU time of all threads (XLA may split a large fusion)
        rates[n] = (64 * n * trips / max(w_i, c_i) / 1e9, 64 * n * (trips // 2) / max(w_c, c_c) / 1e9)
        print(f"batch {n:>6}: 8 independent multiply-add chains {rates[n][0]:.2f} Gflop/s per core "
              f"(wall {64 * n * trips / w_i / 1e9:.2f}), one dependent chain {rates[n][1]:.2f} per core")

    k, trips = 100, 2000

    def dots(m):
        def body(i, m):
            for _ in range(k):
                m = (m @ m) * 0.5
            return m
        return jax.lax.fori_loop(0, trips, body, m)

    w, _ = _best(dots, jnp.eye(3) * 0.9)
    ns = w / (trips * k) * 1e9
    print(f"a chain of {k} 3×3 products (dot and scale, single run): {ns:.0f} ns each")
    return max(r[0] for r in rates.values()), max(r[1] for r in rates.values()), ns


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="descent", help="built-in scenario or TOML file")
    ap.add_argument("--machine", action="store_true", help="also measure XLA CPU's rates here and "
                    "compare them with the aims")
    ap.add_argument("--hlo", help="also count the compiled frame in this HLO text (count_thunks.py --hlo FILE, "
                    "the same scenario)")
    ap.add_argument("--landing-s", type=float, default=720.0, help="flight time of a landing (s)")
    args = ap.parse_args()
    import lemsim  # noqa: F401  (the project's XLA flags, float64)

    body_f, body_t, f, t, weight = arithmetic(args.scenario)
    if args.hlo:
        body_f, body_t, f, t = compiled_arithmetic(args.hlo, weight)
    if not args.machine:
        return
    best, dep, ns = machine()
    frames = args.landing_s * 20.0
    per_frame_s = 12e-3 / frames
    print(f"\nThe batch aim, 12 ms per landing per core over {frames:,.0f} frames: {per_frame_s * 1e9:.0f} ns "
          f"per member-frame, i.e. {body_f / per_frame_s / 1e9:.1f} Gflop/s per core for the every-frame part "
          f"alone ({f / per_frame_s / 1e9:.1f} Gflop/s for the frame average; the {body_t:,.0f} and {t:,.0f} "
          f"transcendentals not counted) against {best:.1f} Gflop/s per core, XLA CPU's best case here "
          f"(independent multiply-adds), {dep:.1f} for a dependent chain")
    print(f"The single-run aim, 0.25 s per landing: {0.25 / frames * 1e6:.1f} µs per frame, "
          f"{0.25 / frames * 1e9 / ns:.0f} thunks at {ns:.0f} ns each")


if __name__ == "__main__":
    main()
