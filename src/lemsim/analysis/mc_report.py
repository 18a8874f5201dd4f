"""The Monte Carlo report: footprint (with the linear-covariance prediction beside the sampled
scatter), histograms, success rate, worst cases, convergence."""

from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np

from lemsim.analysis.montecarlo import column as _col
from lemsim.analysis.montecarlo import ELLIPSE_COVERAGE, ellipse_points, local_map_m, wilson_interval
from lemsim.analysis.report import plt
from lemsim.analysis.summary import GEAR_LIMITS, format_value
from lemsim.units import FT

#: (column, title, axis label, scale) of the histograms
HISTOGRAMS = [
    ("touchdown_vertical_speed_mps", "Touchdown vertical speed", "ft/s", 1.0 / FT),
    ("touchdown_horizontal_speed_mps", "Touchdown horizontal speed", "ft/s", 1.0 / FT),
    ("touchdown_tilt_deg", "Touchdown tilt", "deg", 1.0),
    ("dps_propellant_left_kg", "DPS propellant left", "kg", 1.0),
    ("miss_m", "Miss of the target site", "m", 1.0),
]

#: worst cases: (column, largest or smallest first)
WORST = [("miss_m", True), ("touchdown_vertical_speed_mps", True), ("touchdown_horizontal_speed_mps", True),
         ("touchdown_tilt_deg", True), ("dps_propellant_left_kg", False)]


def footprint(rows, built, out: Path, lc=None, goal: str = "touchdown") -> tuple[Path | None, dict]:
    """Touchdown points on the local map about the target (or their mean), the sample 3σ
    ellipse, the target; every run with a touchdown point drawn, by its end reason — the
    successes (``goal``) in blue, crashes in red, any other end (propellant out, interrupted …) in
    orange; with ``lc`` (an ``analysis.lincov.LinCov``) its predicted mean and 3σ ellipse over them."""
    from lemsim.sim.scenario import _site_latlon_deg

    lat, lon = _col(rows, "touchdown_latitude_deg"), _col(rows, "touchdown_longitude_deg")
    ok = np.isfinite(lat) & np.isfinite(lon)
    info: dict = {}
    if ok.sum() < 1:
        return None, info
    site = _site_latlon_deg(built.scenario)
    ref = site if site is not None else (float(np.mean(lat[ok])), float(np.mean(lon[ok])))
    radius = float(built.params.terrain.reference_radius_m)
    e, nn = local_map_m(lat, lon, ref[0], ref[1], radius)
    reasons = np.array([r["end_reason"] for r in rows])
    fig, ax = plt.subplots(figsize=(7, 6.5))
    drawn = {}
    for why in [goal, "crash"] + sorted(set(reasons[ok]) - {goal, "crash"}):
        sel = ok & (reasons == why)
        colour = {goal: "tab:blue", "crash": "tab:red"}.get(why, "tab:orange")
        if sel.any():
            drawn[why] = int(sel.sum())
            ax.scatter(e[sel], nn[sel], s=8 if why == goal else 14, c=colour, alpha=0.7,
                       marker="o" if why in (goal, "crash") else "x", label=f"{why} ({sel.sum()})")
    if ok.sum() >= 3:
        xy = np.stack([e[ok], nn[ok]])
        mean, cov = xy.mean(axis=1), np.cov(xy)
        pts = ellipse_points(mean, cov, 3.0)
        ax.plot(pts[:, 0], pts[:, 1], "k-", lw=1.2, label=f"3σ ellipse (sample; {ELLIPSE_COVERAGE:.1%} of a normal)")
        info = {"footprint_mean_east_m": mean[0], "footprint_mean_north_m": mean[1],
                "footprint_sigma_east_m": math.sqrt(cov[0, 0]), "footprint_sigma_north_m": math.sqrt(cov[1, 1])}
    fp = None if lc is None else lc.footprint(ref[0], ref[1], radius)
    if fp is not None:
        m_lc, c_lc = fp
        pts = ellipse_points(m_lc, c_lc, 3.0)
        ax.plot(pts[:, 0], pts[:, 1], "--", c="tab:green", lw=1.6, label=f"3σ ellipse (linear covariance; {ELLIPSE_COVERAGE:.1%})")
        ax.plot([m_lc[0]], [m_lc[1]], marker="+", ms=14, mew=2, c="tab:green", ls="none",
                label="mean (linear covariance)")
        info.update({"lincov_mean_east_m": m_lc[0], "lincov_mean_north_m": m_lc[1],
                     "lincov_sigma_east_m": math.sqrt(max(c_lc[0, 0], 0.0)),
                     "lincov_sigma_north_m": math.sqrt(max(c_lc[1, 1], 0.0))})
    ax.plot([0.0], [0.0], marker="*", ms=16, c="gold", mec="k", ls="none",
            label="target site" if site is not None else "mean touchdown")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Landing footprint, {len(rows)} runs")
    path = out / "footprint.png"
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    info["footprint_points"] = drawn            # the points drawn, by end reason
    return path, info


def histograms(rows, out: Path) -> Path | None:
    present = [h for h in HISTOGRAMS if np.isfinite(_col(rows, h[0])).any()]
    if not present:
        return None
    fig, axes = plt.subplots(1, len(present), figsize=(3.6 * len(present), 3.2), squeeze=False)
    for ax, (k, title, unit, scale) in zip(axes[0], present):
        v = _col(rows, k) * scale
        v = v[np.isfinite(v)]
        ax.hist(v, bins=max(5, min(50, int(np.sqrt(v.size)) + 1)), color="tab:blue", alpha=0.8)
        if k in GEAR_LIMITS:
            ax.axvline(GEAR_LIMITS[k] * scale, color="tab:red", ls="--", label="gear limit")
            ax.legend(fontsize=7)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(unit)
    fig.tight_layout()
    path = out / "histograms.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def convergence(rows, out: Path, goal: str = "touchdown") -> Path:
    """Running success rate (end reason ``goal``) with its Wilson interval, running mean and σ of
    the miss (or of the touchdown vertical speed) against the number of runs."""
    n = len(rows)
    ok = np.array([r["end_reason"] == goal for r in rows], float)
    k = np.arange(1, n + 1)
    rate = np.cumsum(ok) / k
    ci = np.array([wilson_interval(int(c), int(m)) for c, m in zip(np.cumsum(ok), k)])
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
    axes[0].plot(k, rate, label="success rate")
    axes[0].fill_between(k, ci[:, 0], ci[:, 1], alpha=0.3, label="Wilson 95 %")
    axes[0].set_xlabel("runs")
    axes[0].set_ylim(-0.02, 1.02)
    axes[0].legend(fontsize=8)
    key = "miss_m" if np.isfinite(_col(rows, "miss_m")).any() else "touchdown_vertical_speed_mps"
    v = _col(rows, key)
    fin = np.isfinite(v)
    cnt = np.cumsum(fin)
    # the sums about the first value, so that a σ small against the mean keeps its digits
    ref = v[fin][0] if fin.any() else 0.0
    d = np.where(fin, v - ref, 0.0)
    s1, s2 = np.cumsum(d), np.cumsum(d * d)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = s1 / cnt
        sd = np.sqrt(np.maximum(s2 / cnt - mean ** 2, 0.0) * cnt / np.maximum(cnt - 1, 1))
        mean = mean + ref
    axes[1].plot(k, mean, label=f"mean {key}")
    axes[1].plot(k, sd, label=f"σ {key}")
    axes[1].set_xlabel("runs")
    axes[1].legend(fontsize=8)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle("Convergence of the statistics with N")
    fig.tight_layout()
    path = out / "convergence.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def worst_cases(rows, folder: Path, count: int = 5) -> list[tuple[str, list[dict]]]:
    out = []
    for k, largest in WORST:
        v = _col(rows, k)
        fin = np.nonzero(np.isfinite(v))[0]
        if not fin.size:
            continue
        order = fin[np.argsort(-v[fin] if largest else v[fin], kind="stable")][:count]
        out.append((k, [rows[i] for i in order]))
    return out


def lincov_table(rows, lc) -> str:
    """HTML: each figure's sampled mean and σ (over the runs that have it) beside the linear
    covariance's."""
    from lemsim.analysis.summary import unit_of

    body = []
    for k, f in enumerate(lc.figures):
        m, sd = float(lc.mean[k]), float(lc.sigma[k])
        if not (math.isfinite(m) and math.isfinite(sd)):
            continue
        v = _col(rows, f)
        v = v[np.isfinite(v)]
        sm = f"{v.mean():.6g}" if v.size else "–"
        s_sd = float(v.std(ddof=1)) if v.size > 1 else math.nan
        ss = f"{s_sd:.4g}" if math.isfinite(s_sd) else "–"
        ratio = sd / s_sd if math.isfinite(s_sd) and s_sd > 0.0 else math.nan
        flag = " ⚠" if math.isfinite(ratio) and not 0.5 <= ratio <= 2.0 else ""
        rs = f"{ratio:.3g}{flag}" if math.isfinite(ratio) else "–"
        body.append(f"<tr><td>{html.escape(f)} [{html.escape(unit_of(f))}]</td><td>{sm}</td><td>{ss}</td>"
                    f"<td>{m:.6g}</td><td>{sd:.4g}</td><td>{rs}</td><td>{v.size}</td></tr>")
    head = ("<tr><th>figure</th><th>sample mean</th><th>sample σ</th><th>linear mean</th><th>linear σ</th>"
            "<th>linear σ / sample σ</th><th>runs</th></tr>")
    excl = "".join(f"<li>{html.escape(x['name'])} ({html.escape(x['dist'])}): {html.escape(x['reason'])}</li>"
                   for x in lc.excluded)
    return ("<h2>Linear covariance</h2><p>First order, J Σ Jᵀ with J the whole-run Jacobian at the dispersions' "
            f"mean point (end reason there: {html.escape(lc.end_reason)}); variables: "
            + html.escape(", ".join(f"{v.column} ({v.dist}, σ {v.sigma:.4g})" for v in lc.variables)) + ". "
            + ("Left out: <ul>" + excl + "</ul>" if excl else "Nothing left out. ")
            + ("The runs' noise keys (sensor noise) are not in the linear model. " if lc.noise == "per-run" else "")
            + "lincov.json holds the covariance and the Jacobian. ⚠: the linear σ is more than twice or less "
            "than half the sampled one: either what the linear model leaves out (the noise, the limit "
            "cycles) dominates that figure, or the first-order model does not describe it (on the "
            "closed-loop descent: the touchdown attitude and horizontal speed, docs/performance.md; "
            "benchmarks/lincov_vs_montecarlo.py tells the two apart).</p><table>" + head + "".join(body) + "</table>")


def report(rows, meta: dict, built, staging: Path, target: Path, lc=None) -> Path:
    figs = [f for f in (footprint(rows, built, staging, lc, meta["success"])[0], histograms(rows, staging),
                        convergence(rows, staging, meta["success"]))
            if f is not None]
    lo, hi = meta["success_rate_ci95"]
    rerun = lambda i: f"lemsim rerun {target} {i}"  # noqa: E731
    parts = [f"<h1>lemsim Monte Carlo: {html.escape(meta['scenario'])}</h1>",
             f"<p>{html.escape(built.scenario.description)}</p>",
             f"<p><b>{meta['successes']} of {meta['runs']}</b> runs {html.escape(meta['success_means'])}: "
             f"success rate {meta['success_rate']:.3f}, 95 % Wilson interval [{lo:.3f}, {hi:.3f}].</p>",
             "<h2>End reasons</h2><table>" + "".join(
                 f"<tr><th>{html.escape(k)}</th><td>{v}</td></tr>" for k, v in meta["end_reasons"].items())
             + "</table>",
             "<p>Dispersed: " + html.escape(", ".join(meta["dispersions"]) or "(noise key only)") + "</p>"]
    failed = [r for r in rows if r["end_reason"] != meta["success"]]
    if failed:
        parts.append("<h2>Failed runs</h2><table><tr><th>index</th><th>end reason</th><th>end time (s)</th>"
                     "<th>rerun</th></tr>" + "".join(
                         f"<tr><td>{r['index']}</td><td>{html.escape(r['end_reason'])}</td>"
                         f"<td>{html.escape(format_value(r.get('end_time_s')))}</td>"
                         f"<td><code>{html.escape(rerun(r['index']))}</code></td></tr>" for r in failed[:200])
                     + "</table>" + (f"<p>… and {len(failed) - 200} more (runs.parquet)</p>" if len(failed) > 200 else ""))
    for k, worst in worst_cases(rows, target):
        parts.append(f"<h3>Worst by {html.escape(k)}</h3><table>" + "".join(
            f"<tr><td>{r['index']}</td><td>{html.escape(format_value(r.get(k)))}</td>"
            f"<td>{html.escape(r['end_reason'])}</td><td><code>{html.escape(rerun(r['index']))}</code></td></tr>"
            for r in worst) + "</table>")
    if lc is not None:
        parts.append(lincov_table(rows, lc))
    elif meta.get("lincov_error"):
        parts.append(f"<h2>Linear covariance</h2><p>not computed: {html.escape(meta['lincov_error'])}</p>")
    parts += [f'<img src="{html.escape(f.name)}" alt="{html.escape(f.stem)}">' for f in figs]
    parts.append("<p><small>One row per run: runs.parquet (index, drawn values, summary figures, end reason); "
                 "montecarlo.json: the statistics.</small></p>")
    page = ("<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>lemsim Monte Carlo</title>"
            "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto}table{border-collapse:collapse}"
            "th,td{border:1px solid #ccc;padding:3px 8px;text-align:left}img{max-width:100%;margin:1em 0}</style>"
            "</head><body>" + "\n".join(parts) + "</body></html>\n")
    path = staging / "report.html"
    path.write_text(page)
    return path
