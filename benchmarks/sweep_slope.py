"""The derivative against a sweep of one variable: where single runs step with the LGC's 2-s
cycle (``lemsim sensitivity --check`` calls it scatter), the least-squares slope of many runs
across ±2σ is the mean slope the derivative should give.

For each variable (``--wrt``, as ``lemsim sensitivity`` spells it; default: each dispersed
variable of the scenario in turn) at the dispersions' mean point: the derivative
(``analysis.sensitivity``) and ``--runs`` single runs evenly over ±``--span`` σ (σ: the
variable's dispersion); prints, per σ, the derivative and the runs' least-squares slope with its
standard error, and the residual scatter, for the touchdown time, the miss downrange and the
propellant left (or the ``--figure`` named; ``--table`` prints the sweep). Prints figures;
asserts nothing. Run:

    PYTHONPATH=src .venv/bin/python benchmarks/sweep_slope.py [SCENARIO] [--wrt NAME] [--runs 41] [--span 2]
        [--figure NAME ...] [--table]
"""

from __future__ import annotations

import argparse
import os

import numpy as np

FIGURES = ("touchdown_time_s", "miss_downrange_m", "dps_propellant_left_kg")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario", nargs="?",
                    default=os.path.join(os.path.dirname(__file__), "descent_dispersed.toml"))
    ap.add_argument("--wrt", action="append", help="a dispersed variable (repeat for several; default: all)")
    ap.add_argument("--runs", type=int, default=41)
    ap.add_argument("--span", type=float, default=2.0, help="half-width of the sweep, in σ")
    ap.add_argument("--figure", action="append",
                    help=f"a figure of analysis.sensitivity.FIGURES (repeat for several; default: {', '.join(FIGURES)})")
    ap.add_argument("--table", action="store_true", help="also print each run's figures (the sweep itself)")
    args = ap.parse_args()

    from lemsim.analysis import derivative_check as dc
    from lemsim.analysis import lincov
    from lemsim.analysis import sensitivity as sens
    from lemsim.sim import dispersions as disp
    from lemsim.sim import scenario

    built = scenario.build(scenario.load(args.scenario))
    variables, _ = lincov.variables(disp.plan(built))
    at = lincov.at_mean(built, variables)
    chosen = [v for v in variables if not args.wrt or v.wrt in args.wrt]
    if not chosen:
        raise SystemExit(f"no dispersed variable named {args.wrt}; the scenario has {[v.wrt for v in variables]}")
    figures = tuple(args.figure or FIGURES)
    unknown = [f for f in figures if f not in sens.FIGURES]
    if unknown:
        raise SystemExit(f"--figure: no figure named {unknown}; the figures are {list(sens.FIGURES)}")
    rows = [sens.FIGURES.index(f) for f in figures]
    for v in chosen:
        w = sens.parse_wrt(v.wrt, at.params, at.state)[0]
        jac = sens.sensitivity(at, v.wrt).jacobian[:, 0]
        moves = np.linspace(-args.span, args.span, args.runs) * v.sigma
        figs = np.array([dc.run_figures(at, *dc.moved(at, w, d))[0] for d in moves])
        print(f"{v.wrt} (σ {v.sigma:g}, {args.runs} runs over ±{args.span:g} σ):")
        if args.table:
            print("  σ      " + "  ".join(f"{f:>24}" for f in figures))
            for d, row in zip(moves, figs):
                print(f"  {d / v.sigma:+.3f} " + "  ".join(f"{row[i]:24.6f}" for i in rows))
        for f, i in zip(figures, rows):
            y = figs[:, i]
            ok = np.isfinite(y)
            slope, icpt = np.polyfit(moves[ok], y[ok], 1)
            res = y[ok] - (slope * moves[ok] + icpt)
            se = np.sqrt(np.sum(res ** 2) / max(ok.sum() - 2, 1) / np.sum((moves[ok] - moves[ok].mean()) ** 2))
            print(f"  {f}: per σ, derivative {jac[i] * v.sigma:+.3f}, runs {slope * v.sigma:+.3f} ± "
                  f"{se * v.sigma:.3f}; residual rms {res.std():.3f}")


if __name__ == "__main__":
    main()
