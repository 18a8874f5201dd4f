"""Where along a run a derivative leaves the runs' mean slope, without a Monte Carlo: per record,
the whole-run jvp (``lemsim sensitivity``'s) of the true altitude and altitude rate — and, where
the run has a CSM, the LEM–CSM range and range rate —, and of the RCS propellant, against the least-squares slope of
``--runs`` single runs with one dispersed variable moved evenly over ±``--span`` σ, per σ.

    PYTHONPATH=src python benchmarks/sweep_track.py SCENARIO --wrt PATH [--runs 11] [--span 2]
           [--from T] [--every K]

A span of a few σ averages over the closed loop's switches (a guidance cycle's tooth, a gate
crossed one cycle later); a span of ±0.05 σ gives the slope inside one tooth. The derived
quantities' tangents include the turn of the local vertical (v · δr̂) and of the line of sight.
The first record where the two columns part is where a derivative model stops describing the
loop (docs/performance.md, session 20). Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse

import numpy as np


def quantities(r, v, rc=None, vc=None):
    """(altitude radius, radial speed[, range, range rate]) of position r, velocity v (and the
    CSM's rc, vc), all M axes."""
    rn = np.linalg.norm(r)
    out = [rn, v @ r / rn]
    if rc is not None:
        rho, rd = rc - r, vc - v
        rng = np.linalg.norm(rho)
        out += [rng, rd @ rho / rng]
    return np.array(out)


def tangents(r, v, dr, dv, rc=None, vc=None, eps=1e-3):
    """The jvp of :func:`quantities` along (dr, dv), the CSM's state fixed (central difference
    of a smooth function at a relative step far above rounding)."""
    return (quantities(r + eps * dr, v + eps * dv, rc, vc) - quantities(r - eps * dr, v - eps * dv, rc, vc)) / (2 * eps)


def one_variable(scenario_path: str, wrt: str):
    """(the scenario built at the dispersions' mean, the variable's σ, its ``parse_wrt`` spec):
    the one dispersed variable a look along the run moves (``lincov.one_variable``); a bad
    scenario or variable exits with its message."""
    from lemsim.analysis import lincov
    from lemsim.analysis import sensitivity as S
    from lemsim.sim import scenario

    try:
        at, chosen = lincov.one_variable(scenario.build(scenario.load(scenario_path)), wrt)
    except scenario.ScenarioError as e:
        raise SystemExit(str(e)) from None
    return at, chosen.sigma, S.parse_wrt(wrt, at.params, at.state)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario")
    ap.add_argument("--wrt", required=True, help="one dispersed variable, as lemsim sensitivity spells it")
    ap.add_argument("--runs", type=int, default=11)
    ap.add_argument("--span", type=float, default=2.0, help="half-width of the sweep, in σ")
    ap.add_argument("--from", dest="t_from", type=float, default=0.0, help="print records from this time on")
    ap.add_argument("--every", type=int, default=10, help="records per printed sample")
    a = ap.parse_args()

    from lemsim.analysis import derivative_check as dc
    from lemsim.analysis import sensitivity as S
    from lemsim.sim.run import run, stops_of

    at, sigma, var = one_variable(a.scenario, a.wrt)
    p, s, cfg = at.params, at.state, at.config
    tr = S.TangentRun.start(p, s, var, cfg.frames_per_record, a.every, stops_of(cfg))
    record_s = cfg.frames_per_record * float(p.dt_s)

    def vec(tel, q, u, k):
        return np.array([tel[f"{q}_{x}_{u}"][k] for x in "xyz"])

    track = {}
    has_csm = False
    for _ in range(int(round(cfg.duration_s / record_s)) // a.every):
        tel, _, _ = tr.step()
        t = round(float(np.asarray(tel["time_s"])[-1]), 6)
        if t < a.t_from - 1e-9:
            continue
        r, v = tr.value("lem.position_m"), tr.value("lem.velocity_mps")
        has_csm = "csm.position_x_m" in tel
        csm = (vec(tel, "csm.position", "m", -1), vec(tel, "csm.velocity", "mps", -1)) if has_csm else ()
        rcs, d_rcs = float(tr.value("lem.rcs_propellant_kg")), float(tr.tangent("lem.rcs_propellant_kg")[0])
        track[t] = (np.append(quantities(r, v, *csm), rcs),
                    np.append(tangents(r, v, tr.tangent("lem.position_m")[0], tr.tangent("lem.velocity_mps")[0], *csm),
                              d_rcs))
    moves = np.linspace(-a.span, a.span, a.runs) * sigma
    rows = []
    for d in moves:
        pp, ss = dc.moved(at, var[0], d)
        _, _, tel = run(pp, ss, cfg)
        tt = np.asarray(tel["time_s"])
        row = {}
        for t in track:
            k = int(np.argmin(np.abs(tt - t)))
            csm = (vec(tel, "csm.position", "m", k), vec(tel, "csm.velocity", "mps", k)) if has_csm else ()
            row[t] = np.append(quantities(vec(tel, "true.position", "m", k), vec(tel, "true.velocity", "mps", k), *csm),
                               tel["rcs.propellant_kg"][k])
        rows.append(row)
    names = (["radius (m)", "radial speed (m/s)"] + (["range (m)", "range rate (m/s)"] if has_csm else [])
             + ["RCS left (kg)"])
    print(f"per σ ({sigma:g}) of {a.wrt}, {a.runs} runs over ±{a.span:g} σ: runs' slope / derivative")
    print("t (s) | " + " | ".join(names))
    for t in sorted(track):
        y = np.array([row[t] for row in rows])
        slope = np.polyfit(moves, y, 1)[0] * sigma
        print(f"{t:8.1f} | " + " | ".join(f"{sl:+.4g} / {jv * sigma:+.4g}" for sl, jv in zip(slope, track[t][1])))


if __name__ == "__main__":
    main()
