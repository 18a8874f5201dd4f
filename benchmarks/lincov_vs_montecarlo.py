"""The closed-loop sensitivities against a Monte Carlo of the same dispersions.

Runs ``lemsim montecarlo SCENARIO --runs N`` and ``lemsim sensitivity SCENARIO --dispersions``
(or reads their outputs with ``--reuse``) and prints, per summary figure: the sampled σ, the σ of
its best linear fit on the sampled variables, and the linear-covariance σ from the Jacobian;
then, per variable, σ_j · slope of the least-squares fit (with its standard error) beside
σ_j · ∂figure/∂variable from forward-mode autodiff. The fit is an estimate of the mean slope
that owes nothing to the derivative code; where the two disagree, the derivative model of some
part of the loop does not describe its mean behaviour (docs/performance.md).

    python benchmarks/lincov_vs_montecarlo.py [--scenario FILE] [--runs 400] [--out DIR] [--reuse]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

HERE = Path(__file__).parent


def _lemsim(*args: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "lemsim.cli", *args], check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def compare(runs_parquet: Path, sensitivity_json: Path, figures: list[str] | None = None) -> None:
    table = pq.read_table(runs_parquet).to_pydict()
    sens = json.loads(sensitivity_json.read_text())
    jac = np.array(sens["jacobian"], dtype=float)
    keys = [w if w.startswith("state.") else "params." + w for w in sens["wrt"]]
    meta = json.loads((runs_parquet.parent / "montecarlo.json").read_text())
    goal = meta.get("success", "touchdown")       # a landing's runs touch down, others fly to the end time
    ok = np.array([r == goal for r in table["end_reason"]])
    x = np.column_stack([np.asarray(table[k], dtype=float) for k in keys])[ok]
    xc = x - x.mean(0)
    sd = x.std(0)
    print(f"{ok.sum()} runs that {meta.get('success_means', goal)} of {ok.size}; {len(keys)} variables")
    for i, fig in enumerate(sens["figures"]):
        if fig not in table or (figures and fig not in figures) or not np.all(np.isfinite(jac[i])):
            continue
        y = np.asarray(table[fig], dtype=float)[ok]
        if not np.all(np.isfinite(y)) or y.std() == 0.0:
            continue
        yc = y - y.mean()
        slope, *_ = np.linalg.lstsq(xc, yc, rcond=None)
        resid = yc - xc @ slope
        se = np.sqrt(np.diag(np.linalg.inv(xc.T @ xc)) * resid.var())
        lin = np.sqrt(np.sum((jac[i] * sd) ** 2))
        print(f"\n{fig}: sampled σ {y.std():.4g}, linear fit σ {np.std(xc @ slope):.4g}, lincov σ {lin:.4g}")
        for j, w in enumerate(sens["wrt"]):
            print(f"  {w:42s} fit {slope[j] * sd[j]:+11.4g} ± {se[j] * sd[j]:<9.2g} autodiff {jac[i, j] * sd[j]:+11.4g}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default=str(HERE / "descent_dispersed.toml"))
    ap.add_argument("--runs", type=int, default=400)
    ap.add_argument("--out", default="runs/lincov-check")
    ap.add_argument("--reuse", action="store_true", help="read the outputs already in --out")
    ap.add_argument("--figures", nargs="*", default=None, help="only these summary figures")
    a = ap.parse_args()
    name = Path(a.scenario).stem.replace("_", "-") if a.scenario.endswith(".toml") else a.scenario
    out = Path(a.out)
    if not a.reuse:
        t_mc = _lemsim("montecarlo", a.scenario, "--runs", str(a.runs), "--out", str(out), "--no-report")
        t_sens = _lemsim("sensitivity", a.scenario, "--dispersions", "--out", str(out))
        print(f"montecarlo {a.runs} runs {t_mc:.1f} s, sensitivity {t_sens:.1f} s (wall, with compiles)")
    base = out / name
    if not (base / "montecarlo" / "runs.parquet").exists():
        base = next(out.glob("*/montecarlo/runs.parquet")).parent.parent
    compare(base / "montecarlo" / "runs.parquet", base / "sensitivity" / "sensitivity.json", a.figures)


if __name__ == "__main__":
    main()
