"""Why single runs of the closed-loop descent scatter: the LGC's phase switches and full-throttle
exits of a run, and of the same run with one variable moved by tiny amounts.

The LGC decides its phase switches on its 2-s cycle, so a change too small to matter otherwise
can move a switch by a whole cycle and the touchdown with it (``lemsim sensitivity --check``
calls this the loop's scatter, ``analysis/derivative_check.py``). Prints, for each move, the
switch times (record times, s after the epoch), the full-throttle exits and the touchdown time,
with the landing radar's noise as the scenario has it and, with ``--quiet-radar``, without it.
Prints figures; asserts nothing. Run:

    PYTHONPATH=src .venv/bin/python benchmarks/switch_scatter.py [--scenario descent]
        [--wrt state.lem.omega_body_radps[0]] [--moves 1e-12 1e-10] [--quiet-radar]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np


def events(built, p, s):
    """(phase switches [(t, from, to)], full-throttle exits [t], touchdown time) of one run."""
    from lemsim.sim.run import run

    final, reason, tel = run(p, s, built.config)
    t, ph = np.asarray(tel["time_s"]), np.asarray(tel["lgc.phase"])
    switches = [(float(t[i]), int(ph[i - 1]), int(ph[i])) for i in range(1, len(t)) if ph[i] != ph[i - 1]]
    ftp = np.asarray(tel["lgc.throttle_command"]) > 0.9
    exits = [float(t[i]) for i in range(1, len(t)) if ftp[i - 1] and not ftp[i]]
    return switches, exits, float(final.touchdown.time_s) if reason == "touchdown" else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="descent")
    ap.add_argument("--wrt", default="state.lem.omega_body_radps[0]", help="the variable moved (as --wrt spells it)")
    ap.add_argument("--moves", type=float, nargs="*", default=[1e-12, 1e-10])
    ap.add_argument("--quiet-radar", action="store_true", help="also without the landing radar's noise")
    args = ap.parse_args()

    from lemsim.analysis import derivative_check as dc
    from lemsim.analysis import sensitivity as sens
    from lemsim.pytree import replace
    from lemsim.sim import scenario

    built = scenario.build(scenario.load(args.scenario))
    cases = [("radar noise as in the scenario", built)]
    if args.quiet_radar:
        lr = built.params.landing_radar
        quiet = replace(lr, range_noise_m=0.0 * lr.range_noise_m, range_noise_fraction=0.0 * lr.range_noise_fraction,
                        velocity_noise_mps=0.0 * lr.velocity_noise_mps,
                        velocity_noise_fraction=0.0 * lr.velocity_noise_fraction)
        cases.append(("no radar noise", dataclasses.replace(built, params=replace(built.params, landing_radar=quiet))))
    for label, b in cases:
        w = sens.parse_wrt(args.wrt, b.params, b.state)[0]
        print(f"{args.scenario}, {label}:")
        for move in [0.0, *args.moves]:
            sw, ex, td = events(b, *dc.moved(b, w, move))
            print(f"  {w.name} {move:+g}: phase switches {[(t, f'{a}->{c}') for t, a, c in sw]}, "
                  f"full-throttle exits {ex}, touchdown {td:.3f} s")


if __name__ == "__main__":
    main()
