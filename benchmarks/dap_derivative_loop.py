"""The DAP's derivative model (DAP-9) as a sampled loop: where its gains come from.

One control axis, one DAP cycle Δt per step, the model's linear law acting on the rate estimate
(DAP-6) as ``lgc.autopilot`` does, the jets' impulse placed at c in the cycle (the attitude moves by
c u Δt: c = ¾ for a pulse in the first of two 50-ms frames, ¼ in the second):

    θ′ = θ + (ω + c u) Δt,  ω′ = ω + u,  u = −(k_p θ + k_r ω̂ + f d̂) Δt
    innovation = (ω + c u) − (ω̂ + ½ u + ½ d̂ Δt)         (the mean measured rate over the cycle)
    ω̂′ = ω̂ + u + d̂ Δt + K_ω innovation,  d̂′ = d̂ + K_α innovation / Δt

(f = 1: the model also cancels the rate estimate's disturbance, as ``lgc.autopilot`` does; the
gains were chosen with f = 0, the search below). Prints, for the chosen gains and the
alternatives the docs discuss, the spectral radius per cycle over c and the integrated lag behind
a unit step of the command (∑|θ| Δt), and the search that picks the gains: the least lag at
c = ¾ among the laws whose every mode decays at least as fast as ``--radius`` for every c in
(0, 1].

    python benchmarks/dap_derivative_loop.py [--radius 0.9]
"""

from __future__ import annotations

import argparse

import numpy as np

from lemsim.lgc.autopilot import DapParams


def loop_matrix(kp, kr, c, dt, k_w, k_a, f=0.0):
    """The one-axis loop's transition matrix over a cycle, state (θ, ω, ω̂, d̂)."""
    gain = np.array([-kp * dt, 0.0, -kr * dt, -f * dt])         # u as a row on the state
    m = np.zeros((4, 4))
    m[0] = np.array([1.0, dt, 0.0, 0.0]) + c * dt * gain
    m[1] = np.array([0.0, 1.0, 0.0, 0.0]) + gain
    innov = np.array([0.0, 1.0, -1.0, -0.5 * dt]) + (c - 0.5) * gain
    m[2] = np.array([0.0, 0.0, 1.0, dt]) + gain + k_w * innov
    m[3] = np.array([0.0, 0.0, 0.0, 1.0]) + k_a * innov / dt
    return m


def radius(kp, kr, c, dt, k_w, k_a, f=0.0):
    return float(np.max(np.abs(np.linalg.eigvals(loop_matrix(kp, kr, c, dt, k_w, k_a, f)))))


def step_lag(kp, kr, c, dt, k_w, k_a, cycles=400):
    """∑|θ| Δt after a unit step of the command (θ the error), s; inf if it diverges."""
    m = loop_matrix(kp, kr, c, dt, k_w, k_a)
    x = np.array([1.0, 0.0, 0.0, 0.0])
    total = 0.0
    for _ in range(cycles):
        total += abs(x[0]) * dt
        x = m @ x
        if not np.isfinite(x).all() or abs(x[0]) > 1e6:
            return float("inf")
    return total


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--radius", type=float, default=0.9, help="the slowest mode allowed, per cycle")
    args = ap.parse_args()
    p = DapParams.default()
    dt, k_w, k_a = float(p.cycle_s), float(p.rate_gain), float(p.disturbance_gain)
    kp0, kr0 = float(p.tangent_attitude_gain_per_s2), float(p.tangent_rate_gain_per_s)
    cs = (0.05, 0.1, 0.25, 0.5, 0.75, 1.0)
    print(f"cycle {dt} s, K_ω {k_w}, K_α {k_a}; spectral radius per cycle / step lag (s) at c =")
    print(f"{'k_p, k_r':>22s} " + " ".join(f"{c:>13.2f}" for c in cs))
    rows = [("default", kp0, kr0), ("session 9-18", 2.25, 2.4), ("ω = 9, ζ = 0.8", 81.0, 14.4),
            ("deadbeat, c = 1", 1 / dt ** 2, 1 / dt), ("deadbeat, c = ½", 1 / dt ** 2, 1.5 / dt)]
    for name, kp, kr in rows:
        cells = []
        for c in cs:
            lag = step_lag(kp, kr, c, dt, k_w, k_a)
            cells.append(f"{radius(kp, kr, c, dt, k_w, k_a):6.3f}/{lag:6.3f}" if np.isfinite(lag)
                         else f"{radius(kp, kr, c, dt, k_w, k_a):6.3f}/   inf")
        print(f"{name + f' ({kp:g}, {kr:g})':>22s} " + " ".join(cells))
    cells = [f"{radius(kp0, kr0, c, dt, k_w, k_a, 1.0):6.3f}" for c in cs]
    print(f"{'default, with d̂':>22s} " + " ".join(f"{x:>13s}" for x in cells) + "  (radius only)")
    grid_c = np.linspace(0.02, 1.0, 50)
    best = None
    for kp in np.arange(20.0, 121.0, 2.0):
        for kr in np.arange(5.0, 16.01, 0.25):
            if max(radius(kp, kr, c, dt, k_w, k_a) for c in grid_c) >= args.radius:
                continue
            lag = step_lag(kp, kr, 0.75, dt, k_w, k_a)
            if best is None or lag < best[0]:
                best = (lag, kp, kr)
    if best is None:
        print(f"no gains keep every mode under {args.radius} per cycle")
    else:
        lag, kp, kr = best
        print(f"least step lag at c = 3/4 with every mode <= {args.radius} per cycle for c in (0, 1]: "
              f"k_p {kp:g} /s^2, k_r {kr:g} /s (k_p dt^2 {kp * dt * dt:.2f}, k_r dt {kr * dt:.2f}), lag {lag:.3f} s")


if __name__ == "__main__":
    main()
