"""Where along a run the sensitivities part from the Monte Carlo: per time, the derivative of the
altitude, the altitude rate and the LGC's mass estimate w.r.t. chosen dispersed variables (the
whole-run jvp of ``lemsim sensitivity``, sampled every ``--every-s`` seconds) beside the
least-squares slopes of the same channels over a Monte Carlo's runs (its per-run telemetry), both
per σ of the variable (the sample's σ).

    python benchmarks/lincov_track.py [--scenario FILE] [--wrt PATH[,PATH…]] [--runs 400]
           [--every-s 5] [--mc DIR] [--out DIR] [--plot FILE.png]

``--mc DIR`` reads an existing ``lemsim montecarlo … --telemetry-every K`` folder (its
``montecarlo/`` folder) instead of running one. The slopes are an estimate of the mean response
that owes nothing to the derivative code; the first time the two columns part is where a derivative
model stops describing the loop's mean behaviour (docs/performance.md, "Where the derivative leaves
the Monte Carlo"). Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

HERE = Path(__file__).parent


def tangent_track(scenario_path: str, wrt: str, records_per_sample: int):
    """[(t, {channel: (K,) derivative})] every ``records_per_sample`` records until touchdown (a
    run that starts on the surface: until it lands again, or its end)."""
    from lemsim.analysis import sensitivity as S
    from lemsim.sim import scenario
    from lemsim.sim.run import stops_of

    built = scenario.build(scenario.load(scenario_path))
    p, s, cfg = built.params, built.state, built.config
    variables = S.parse_wrt(wrt, p, s)
    tr = S.TangentRun.start(p, s, variables, cfg.frames_per_record, records_per_sample, stops_of(cfg))
    out = []
    end = int(round(cfg.duration_s / (cfg.frames_per_record * float(p.dt_s))))
    flown = False
    for _ in range(end // records_per_sample):
        tel, _, _ = tr.step()
        pos, vel = tr.value("lem.position_m"), tr.value("lem.velocity_mps")
        up = pos / np.linalg.norm(pos)
        dpos = tr.tangent("lem.position_m")
        # δ(v · r̂) = δv · r̂ + v · δr̂, δr̂ = (δr − r̂ (r̂ · δr)) / |r| (the local vertical turns
        # with the position's tangent: v_h δx_h / r, large at orbital speed)
        dup = (dpos - np.outer(dpos @ up, up)) / np.linalg.norm(pos)
        out.append((float(np.asarray(tel["time_s"])[-1]),
                    {"true.altitude_m": dpos @ up,
                     "true.altitude_rate_mps": tr.tangent("lem.velocity_mps") @ up + dup @ vel,
                     "lgc.mass_kg": tr.tangent("lgc.mass_kg").reshape(len(variables))}))
        landed = float(np.asarray(tel["true.landed"])[-1]) > 0.5
        if landed and flown:                     # a landing ends the track (an ascent starts landed)
            break
        flown = flown or not landed
    return [v.name for v in variables], out


def mc_slopes(mc_dir: Path, names: list[str], times: list[float], channels: list[str]):
    """{t: {channel: (K,) slope per σ}} and the σ of each variable, from the runs' telemetry."""
    runs = pq.read_table(mc_dir / "runs.parquet").to_pydict()
    keys = [k for k in runs if k.startswith(("params.", "state."))]
    x = np.column_stack([np.asarray(runs[k], dtype=float) for k in keys])
    sigma = x.std(0)
    design = np.column_stack([np.ones(len(x)), (x - x.mean(0)) / np.where(sigma > 0, sigma, 1.0)])
    cols = [1 + keys.index(n if n.startswith("state.") else "params." + n) for n in names]
    tels = {int(i): pq.read_table(mc_dir / "telemetry" / f"run_{int(i):06d}.parquet").to_pydict()
            for i in runs["index"]}
    row_of = {int(i): r for r, i in enumerate(runs["index"])}
    out = {}
    for t in times:
        hits = []
        for i, tel in tels.items():
            k = np.nonzero(np.abs(np.asarray(tel["time_s"]) - t) < 1e-6)[0]
            if k.size:
                hits.append((i, int(k[0])))
        if len(hits) < 0.75 * len(tels):
            continue
        rows = [row_of[i] for i, _ in hits]
        out[t] = {ch: np.linalg.lstsq(design[rows], np.array([tels[i][ch][k] for i, k in hits]), rcond=None)[0][cols]
                  for ch in channels}
    return out, {n: float(sigma[c - 1]) for n, c in zip(names, cols)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default=str(HERE / "descent_dispersed.toml"))
    ap.add_argument("--wrt", default="propulsion.dps_exhaust_velocity_mps,mass.descent_dry_kg")
    ap.add_argument("--runs", type=int, default=400)
    ap.add_argument("--every-s", type=float, default=5.0, help="sample interval (a multiple of the record)")
    ap.add_argument("--mc", type=Path, help="an existing montecarlo/ folder with per-run telemetry")
    ap.add_argument("--out", type=Path, default=Path("runs/lincov-track"))
    ap.add_argument("--plot", type=Path, help="also draw the two columns against time in this PNG")
    a = ap.parse_args()
    from lemsim.sim import scenario

    built = scenario.build(scenario.load(a.scenario))
    record_s = built.config.frames_per_record * float(built.params.dt_s)
    every = max(1, int(round(a.every_s / record_s)))
    mc_dir = a.mc
    if mc_dir is None:
        subprocess.run([sys.executable, "-m", "lemsim.cli", "montecarlo", a.scenario, "--runs", str(a.runs),
                        "--telemetry-every", str(every), "--out", str(a.out), "--no-report"], check=True,
                       stdout=subprocess.DEVNULL)
        mc_dir = a.out / built.scenario.name / "montecarlo"
    names, track = tangent_track(a.scenario, a.wrt, every)
    channels = ["true.altitude_m", "true.altitude_rate_mps", "lgc.mass_kg"]
    slopes, sigma = mc_slopes(mc_dir, names, [t for t, _ in track], channels)
    print("per σ of: " + ", ".join(f"[{j}] {n} (σ {sigma[n]:.4g})" for j, n in enumerate(names)))
    print("t (s) | " + " | ".join(f"{ch}: MC slope / derivative" for ch in channels))
    for t, tan in track:
        if t not in slopes:
            continue
        cells = []
        for ch in channels:
            d = tan[ch] * np.array([sigma[n] for n in names])
            cells.append("  ".join(f"{m:+9.3f} / {v:+9.3f}" for m, v in zip(slopes[t][ch], d)))
        print(f"{t:6.1f} | " + " | ".join(cells))
    if a.plot is not None:
        plot_track(a.plot, names, sigma, track, slopes, channels)
        print(f"figure: {a.plot}")


def plot_track(path: Path, names, sigma, track, slopes, channels) -> None:
    """One panel per channel and variable: the runs' slope per σ (points) and the derivative per σ
    (line) against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    units = {"true.altitude_m": "m", "true.altitude_rate_mps": "m/s", "lgc.mass_kg": "kg"}
    times = [t for t, _ in track if t in slopes]
    fig, axes = plt.subplots(len(channels), len(names), figsize=(5.5 * len(names), 2.6 * len(channels)),
                             sharex=True, squeeze=False)
    for r, ch in enumerate(channels):
        for c, n in enumerate(names):
            ax = axes[r][c]
            ax.plot(times, [slopes[t][ch][c] for t in times], ".", ms=3, color="tab:gray", label="Monte Carlo slope")
            ax.plot([t for t, _ in track], [tan[ch][c] * sigma[n] for _, tan in track], color="tab:blue",
                    lw=1.2, label="derivative")
            ax.axhline(0.0, color="k", lw=0.5)
            ax.set_ylabel(f"{ch} per σ ({units.get(ch, '')})", fontsize=8)
            if r == 0:
                ax.set_title(f"per σ of {n} ({sigma[n]:.4g})", fontsize=9)
            if r == len(channels) - 1:
                ax.set_xlabel("time (s)")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    main()
