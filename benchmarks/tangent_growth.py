"""Where a sensitivity's tangents grow: the whole-run jvp of ``lemsim sensitivity``, chunk by
chunk, printing after each chunk the state leaves with the largest tangents (max |∂leaf/∂var|
over the variables and the leaf's elements) and the propellant's.

    python benchmarks/tangent_growth.py SCENARIO --wrt PATH[,PATH…] [--records-per-chunk 20]
           [--chunks 40] [--top 5] [--watch LEAF[,LEAF…]] [--from T]

``--watch`` adds the named state leaves (e.g. lem.velocity_mps) to every line; ``--from`` prints
only the chunks that end after T seconds.

A tangent growing by a constant factor per chunk is a loop whose linearisation is unstable
(docs/performance.md, "The DAP's derivative (DAP-9)"); a bounded one that jumps at an event is
a switch whose time the pathwise derivative holds fixed.
"""

from __future__ import annotations

import argparse

import numpy as np

from lemsim.analysis import sensitivity as S
from lemsim.sim import scenario
from lemsim.sim.run import stops_of


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario")
    ap.add_argument("--wrt", required=True)
    ap.add_argument("--records-per-chunk", type=int, default=20)
    ap.add_argument("--chunks", type=int, default=40)
    ap.add_argument("--top", type=int, default=5)
    ap.add_argument("--watch", default="")
    ap.add_argument("--from", dest="t_from", type=float, default=-1.0)
    a = ap.parse_args()
    built = scenario.build(scenario.load(a.scenario))
    p, s, cfg = built.params, built.state, built.config
    wrt = S.parse_wrt(a.wrt, p, s)
    tr = S.TangentRun.start(p, s, wrt, cfg.frames_per_record, a.records_per_chunk, stops_of(cfg))
    names = tr.carried
    for _ in range(a.chunks):
        tel, tel_tan, _ = tr.step()
        ts = tr.ts
        mags = [float(np.max(np.abs(np.asarray(x)))) if np.asarray(x).size else 0.0 for x in ts]
        order = np.argsort(mags)[::-1][:a.top]
        landed = float(np.asarray(tel["true.landed"])[-1]) > 0.5
        prop = float(np.max(np.abs(np.asarray(tel_tan["dps.propellant_kg"]))))
        t = float(np.asarray(tel["time_s"])[-1])
        watched = [w for w in a.watch.split(",") if w]
        if t > a.t_from:
            print(f"t = {t:7.1f} s  propellant {prop:9.3g} | "
                  + "  ".join(f"{names[i]} {mags[i]:.2g}" for i in order)
                  + "".join(f" | {w} {np.array2string(np.asarray(ts[names.index(w)]).ravel(), precision=3)}"
                            for w in watched if w in names), flush=True)
        if landed:
            break


if __name__ == "__main__":
    main()
