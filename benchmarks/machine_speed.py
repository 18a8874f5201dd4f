"""How fast this machine is now, on work shaped like the simulator's: figures to print beside a
benchmark's, so that timings from different sessions (or a noisy neighbour on a shared host)
can be compared.

Two probes, each the fastest of ``repeats`` timings of a fixed workload:

* ``fused_ns_per_flop`` — a jitted float64 chain of multiply-adds on a batch of 100 × 3 values,
  2,000 trips of a ``fori_loop`` (the shape of a vmapped batch frame's fusions);
* ``python_us`` — a fixed pure-Python loop (tracing, lowering and the host-side bookkeeping are
  interpreter-bound).

Run alone: ``.venv/bin/python benchmarks/machine_speed.py``; the other benchmarks call
:func:`describe` in their header line.
"""

from __future__ import annotations

import time


def _fastest(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def measure(repeats: int = 5) -> dict:
    """{"fused_ns_per_flop": …, "python_us": …} (see the module docstring)."""
    import jax
    import jax.numpy as jnp

    import lemsim  # noqa: F401  (float64, the XLA flags every benchmark runs under)

    trips, chain = 2000, 16
    x0 = jnp.linspace(0.1, 0.9, 300).reshape(100, 3)

    def body(_, a):
        for _ in range(chain):
            a = a * 0.999 + 0.001
        return a

    fused = jax.jit(lambda a: jax.lax.fori_loop(0, trips, body, a))
    fused(x0).block_until_ready()
    t_fused = _fastest(lambda: fused(x0).block_until_ready(), repeats)

    def py():
        s = 0.0
        for i in range(200_000):
            s += (i % 7) * 0.5
        return s

    t_py = _fastest(py, repeats)
    return {"fused_ns_per_flop": t_fused / (trips * chain * 2 * x0.size) * 1e9, "python_us": t_py * 1e6 / 200_000 * 1000}


def describe(repeats: int = 5) -> str:
    """One line: the two probes, to print beside a benchmark's figures."""
    m = measure(repeats)
    return (f"machine speed: fused float64 {m['fused_ns_per_flop']:.3f} ns per flop (batch 100 x 3), "
            f"Python loop {m['python_us']:.0f} us per 1,000 iterations")


if __name__ == "__main__":
    print(describe())
