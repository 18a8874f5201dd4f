"""Frame by frame through a window of a run: each RCS jet's on-time commanded by the LGC and its
whole-run derivative (``lemsim sensitivity``'s jvp) per σ of one dispersed variable, with the
RCS propellant's derivative step — where a derivative model of the DAP or of a burn's pulses goes
wrong, the jets show it (docs/performance.md, session 21: the braking's moved Y and Z pulses, the
attitude jets' merge).

    PYTHONPATH=src python benchmarks/jet_track.py SCENARIO --wrt PATH --at T [--frames 30] [--all]

The run is pushed forward in records of the scenario's rate up to T, then one frame a record.
Only frames where some jet fires (or the propellant's derivative moves) are printed, unless
``--all``. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from sweep_track import one_variable  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario")
    ap.add_argument("--wrt", required=True, help="one dispersed variable, as lemsim sensitivity spells it")
    ap.add_argument("--at", type=float, required=True, help="the window's start (s)")
    ap.add_argument("--frames", type=int, default=30, help="frames stepped one by one from there")
    ap.add_argument("--all", action="store_true", help="print every frame")
    a = ap.parse_args()

    from lemsim.analysis import sensitivity as S
    from lemsim.sim.run import stops_of

    at, sigma, var = one_variable(a.scenario, a.wrt)
    p, s, cfg = at.params, at.state, at.config
    if not 0.0 <= a.at < cfg.duration_s:
        raise SystemExit(f"--at: {a.at} s is outside the run (0 … {cfg.duration_s} s)")
    tr = S.TangentRun.start(p, s, var, cfg.frames_per_record, 1, stops_of(cfg))
    record_s = cfg.frames_per_record * float(p.dt_s)
    t = 0.0
    while t + record_s <= a.at + 1e-9:
        tel, _, _ = tr.step()
        t = float(np.asarray(tel["time_s"])[-1])
    tr.rechunk(1, 1)
    np.set_printoptions(linewidth=200, precision=4, suppress=True)
    print(f"per σ ({sigma:g}) of {a.wrt}: the LGC's jet on-times (s) and their derivative; the RCS propellant's")
    prev = float(tr.tangent("lem.rcs_propellant_kg")[0]) * sigma
    for _ in range(a.frames):
        tel, _, _ = tr.step()
        t = float(np.asarray(tel["time_s"])[-1])
        d = float(tr.tangent("lem.rcs_propellant_kg")[0]) * sigma
        jets = tr.value("lgc.jets_s")
        if a.all or np.any(jets > 0.0) or abs(d - prev) > 1e-4:
            print(f"{t:9.1f} s  RCS derivative {d:+.4f} kg (step {d - prev:+.4f})")
            print("    on-time   ", jets)
            print("    derivative", tr.tangent("lgc.jets_s")[0] * sigma)
        prev = d


if __name__ == "__main__":
    main()
