"""Report figures (PNG) and a one-page HTML report of a run."""

from __future__ import annotations

import html
import os
import warnings
from pathlib import Path
from typing import Callable

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lemsim.analysis.window_view import window_view_figures  # noqa: E402
from lemsim.units import FT  # noqa: E402

# (file stem, title, y-axis label with the unit, [(channel, scale, legend label)])
_PANELS = [
    ("altitude", "Altitude above terrain", "km", [("true.altitude_m", 1e-3, "true")]),
    ("speed", "Speeds", "m/s", [("true.inertial_speed_mps", 1.0, "inertial"),
                                ("true.horizontal_speed_mps", 1.0, "horizontal, surface-relative")]),
    ("altitude_rate", "Altitude rate", "m/s", [("true.altitude_rate_mps", 1.0, "true")]),
    ("throttle", "DPS throttle", "% of rated thrust", [("dps.throttle", 100.0, "actual"),
                                                        ("dps.throttle_command", 100.0, "command")]),
    ("attitude", "Attitude relative to LVLH (unwrapped)", "deg", [("true.pitch_deg", 1.0, "pitch"),
                                                                  ("true.yaw_deg", 1.0, "yaw"),
                                                                  ("true.roll_deg", 1.0, "roll")]),
    ("mass", "Mass and propellant", "kg", [("true.mass_kg", 1.0, "mass"), ("dps.propellant_kg", 1.0, "DPS"),
                                           ("aps.propellant_kg", 1.0, "APS")]),
]

#: angles that wrap at ±180° and are drawn unwrapped
_ANGLES = {"true.pitch_deg", "true.yaw_deg", "true.roll_deg", "dps.gimbal_pitch_deg", "dps.gimbal_roll_deg",
           "true.longitude_deg"}

#: Apollo 11 powered descent as flown (../shared/REFERENCES.md, "Powered descent", from the SP-4029
#: timeline and the LGC displays): (event, seconds after PDI, altitude ft or None, ḣ ft/s or None)
APOLLO11_MILESTONES = [
    ("PDI", 0.0, 49_971.0, -2.2),
    ("throttle-down", 386.0, 23_000.0, None),
    ("high gate", 507.0, 7_129.0, -125.0),
    ("low gate", 617.0, 410.0, -10.0),
    ("touchdown", 754.9, 0.0, None),
]


def fixed_layout(fig, **margins) -> None:
    """Subplot margins set once instead of ``fig.tight_layout()``, which measures every tick
    label and title (a third of the report's drawing time; benchmarks/bench_startup.py). The
    margins are tight_layout's on the default run with room for wider tick labels."""
    fig.subplots_adjust(**margins)


def series(tel: dict, name: str, scale: float = 1.0) -> np.ndarray:
    """A channel scaled for a plot; angles unwrapped (no jumps at ±180°)."""
    y = np.asarray(tel[name], dtype=float)
    if name in _ANGLES or name.endswith("_deg") and ("pitch" in name or "roll" in name or "yaw" in name):
        finite = np.isfinite(y)
        if finite.any():
            y = y.copy()
            y[finite] = np.degrees(np.unwrap(np.radians(y[finite])))
    return y * scale


def _landed(tel: dict) -> bool:
    return "true.landed" in tel and len(tel["true.landed"]) > 0 and float(np.asarray(tel["true.landed"])[-1]) > 0.5


def pdi_time(tel: dict) -> float | None:
    """Time of the first LGC guidance cycle (phase > 0), or None."""
    if "lgc.phase" not in tel:
        return None
    ph = np.asarray(tel["lgc.phase"])
    on = np.nonzero(ph > 0.5)[0]
    return float(np.asarray(tel["time_s"])[on[0]]) if on.size else None


def figures(tel: dict, out_dir: Path, summary: dict | None = None) -> list[Path]:
    """Write the standard figures; returns their paths, the most telling first (the descent
    figure on a powered descent)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    descent = None
    if pdi_time(tel) is not None and "lgc.altitude_m" in tel and _is_descent(tel, summary):
        lat_s = tel.get("lgc.site_latitude_deg")
        lon_s = tel.get("lgc.site_longitude_deg")
        site = (None if lat_s is None else float(np.asarray(lat_s)[-1]),
                None if lon_s is None else float(np.asarray(lon_s)[-1]))
        # the largest figure (8 axes) is drawn beside the others where the machine allows
        descent = in_child(lambda: descent_figure(tel, out_dir, *site), out_dir / "descent.png")
    try:
        t = np.asarray(tel["time_s"])
        paths = []
        fig, axes = plt.subplots(3, 2, figsize=(11, 9), sharex=True)
        for ax, (_, title, unit, panel) in zip(axes.flat, _PANELS):
            for name, scale, label in panel:
                if name in tel:
                    ax.plot(t, series(tel, name, scale), label=label)
            ax.set_title(title)
            ax.set_ylabel(unit)
            ax.grid(True, alpha=0.3)
            if len(panel) > 1:
                ax.legend(fontsize=8)
        for ax in axes[-1]:
            ax.set_xlabel("time from epoch (s)")
        fixed_layout(fig, left=0.075, right=0.985, bottom=0.065, top=0.96, wspace=0.2, hspace=0.18)
        p = out_dir / "timeline.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        paths.append(p)

        landed = _landed(tel)
        fig, ax = plt.subplots(figsize=(8, 4))
        lon = series(tel, "true.longitude_deg")
        ax.plot(lon, tel["true.latitude_deg"], lw=1.0)
        ax.plot(lon[:1], tel["true.latitude_deg"][:1], "go", label="start")
        ax.plot(lon[-1:], tel["true.latitude_deg"][-1:], "rs", label="touchdown" if landed else "end")
        ax.set_xlabel("selenographic longitude (deg E)")
        ax.set_ylabel("latitude (deg)")
        ax.set_title("Ground track")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        fixed_layout(fig, left=0.11, right=0.98, bottom=0.15, top=0.905)
        p = out_dir / "ground_track.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        paths.append(p)
        if "lgc.ascent_phase" in tel and np.any(np.asarray(tel["lgc.ascent_phase"]) > 0.5):
            paths.insert(0, ascent_figure(tel, out_dir, summary))
        if "rdv.stage" in tel and np.any(np.asarray(tel["rdv.stage"]) > 0.5):
            paths.insert(0, rendezvous_figure(tel, out_dir, summary))
        paths += window_view_figures(tel, out_dir)
    finally:
        first = descent() if descent is not None else None
    if first is not None:
        paths.insert(0, first)
    return paths


def parallel_drawing() -> bool:
    """Whether :func:`in_child` draws in a forked process: a POSIX fork and at least two usable
    CPUs, unless ``LEMSIM_DRAW_PROCESSES=1``."""
    if not hasattr(os, "fork") or os.environ.get("LEMSIM_DRAW_PROCESSES", "") == "1":
        return False
    try:
        return len(os.sched_getaffinity(0)) >= 2
    except AttributeError:
        return (os.cpu_count() or 1) >= 2


def in_child(draw: Callable[[], Path], path: Path) -> Callable[[], Path]:
    """Start ``draw()``, which writes the figure ``path`` and returns it, in a forked child
    process, so that it is drawn while this process draws the others (each figure is matplotlib
    work on one core; docs/performance.md, "Start-up of a warm run"). Returns a function that
    waits for the child and returns ``path``. The child only draws and writes ``path`` (no JAX,
    no output streams) and leaves by ``os._exit``; where it fails, or no fork is possible,
    ``draw()`` runs here, so an error is raised in this process as it would be without the
    child. Without :func:`parallel_drawing` it is ``draw()`` at once."""
    if not parallel_drawing():
        done = draw()
        return lambda: done
    with warnings.catch_warnings():
        # JAX's warning (and Python 3.12's) that a fork of a threaded process may deadlock: the
        # child runs no JAX and takes no lock another thread may hold (matplotlib and numpy only)
        warnings.simplefilter("ignore", RuntimeWarning)
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            pid = os.fork()
        except OSError:
            pid = -1
    if pid < 0:
        done = draw()
        return lambda: done
    if pid == 0:                                            # the child
        code = 1
        try:
            code = 0 if draw() == path else 1
        except BaseException:  # noqa: BLE001 - the parent draws it again and raises there
            code = 1
        finally:
            os._exit(code)

    def wait() -> Path:
        _, status = os.waitpid(pid, 0)
        if os.waitstatus_to_exitcode(status) == 0 and path.is_file():
            return path
        return draw()

    return wait


def rendezvous_figure(tel: dict, out_dir: Path, summary: dict | None = None) -> Path:
    """Rendezvous (program 3): :func:`rendezvous_axes` saved as ``rendezvous.png``."""
    fig = rendezvous_axes(tel, summary)
    p = out_dir / "rendezvous.png"
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return p


def rendezvous_axes(tel: dict, summary: dict | None = None):
    """The rendezvous figure: range and range rate (true, and the RR's readings), the LOS angles
    in platform axes, the LGC's position and velocity errors with their ±3σ envelopes, the
    corrections as they happen (grey lines, each labelled with its time and sensed Δv from the
    summary) and the RCS and APS propellant. Returns the matplotlib Figure."""
    t = np.asarray(tel["time_s"])
    on = np.asarray(tel["rdv.stage"]) > 0.5
    x = t[on]
    fig, ax = plt.subplots(6, 1, figsize=(10, 15), sharex=True)
    rng = np.asarray(tel["csm.range_m"])[on]
    ax[0].semilogy(x, rng, label="range (true)")
    rr = np.asarray(tel["rr.range_m"])[on]
    good = np.asarray(tel["rr.data_good"])[on] > 0.5
    ax[0].semilogy(x[good], rr[good], ".", ms=2, label="RR range (LGC counts)")
    ax[0].set_ylabel("m")
    ax[1].plot(x, np.asarray(tel["rdv.range_rate_mps"])[on], label="range rate (true)")
    rrr = np.asarray(tel["rr.range_rate_mps"])[on]
    ax[1].plot(x[good], rrr[good], ".", ms=2, label="RR range rate (LGC counts)")
    ax[1].set_ylabel("m/s")
    ax[2].plot(x, np.asarray(tel["rdv.los_azimuth_deg"])[on], label="LOS azimuth A (platform)")
    ax[2].plot(x, np.asarray(tel["rdv.los_elevation_deg"])[on], label="LOS elevation E (platform)")
    ax[2].set_ylabel("deg")
    for i, a in enumerate("xyz"):
        e = np.asarray(tel[f"rdv.error_position_{a}_m"])[on]
        sg = np.asarray(tel[f"rdv.sigma3_position_{a}_m"])[on]
        line, = ax[3].plot(x, e, label=f"error {a.upper()}")
        ax[3].plot(x, sg, ":", color=line.get_color(), lw=0.8)
        ax[3].plot(x, -sg, ":", color=line.get_color(), lw=0.8)
        e = np.asarray(tel[f"rdv.error_velocity_{a}_mps"])[on]
        sg = np.asarray(tel[f"rdv.sigma3_velocity_{a}_mps"])[on]
        line, = ax[4].plot(x, e, label=f"error {a.upper()}")
        ax[4].plot(x, sg, ":", color=line.get_color(), lw=0.8)
        ax[4].plot(x, -sg, ":", color=line.get_color(), lw=0.8)
    ax[3].set_ylabel("m (dotted ±3σ)")
    ax[4].set_ylabel("m/s (dotted ±3σ)")
    ax[3].set_ylim(-600, 600)
    ax[4].set_ylim(-1.5, 1.5)
    ax[5].plot(x, np.asarray(tel["rcs.propellant_kg"])[on], label="RCS propellant (kg)")
    ax[5].plot(x, np.asarray(tel["aps.propellant_kg"])[on], label="APS propellant (kg)")
    ax[5].plot(x, np.asarray(tel["rdv.burn_delta_v_mps"])[on], label="burns' sensed ΔV (m/s)")
    ax[5].set_yscale("symlog", linthresh=10.0)
    ax[5].set_xlabel("time from epoch (s)")
    for c in (summary or {}).get("corrections", []):
        for a_ in ax:
            a_.axvline(c["time_s"], color="0.6", lw=0.6)
        ax[5].annotate(f"{c['time_s']:.0f} s\nΔv {c['delta_v_mps']:.2f} m/s", (c["time_s"], 1.0),
                       xycoords=("data", "axes fraction"), fontsize=6, va="top", rotation=90, color="0.3")
    for a_ in ax:
        a_.grid(True, alpha=0.3)
        a_.legend(fontsize=8)
    title = "Rendezvous (program 3): range, range rate, LOS, estimator errors, burns (grey lines)"
    if summary and "final_range_m" in summary:
        title += f"\nfinal range {summary['final_range_m']:.0f} m, range rate {summary['final_range_rate_mps']:.2f} m/s"
    ax[0].set_title(title)
    fig.tight_layout()
    return fig


def ascent_figure(tel: dict, out_dir: Path, summary: dict | None = None) -> Path:
    """Powered ascent (sheet N): altitude, ḣ, inertial horizontal speed, pitch, T_GO and |V̄_G|,
    the fitted V_e and τ against the true values (V_e of the burn's total flow, τ = m/ṁ from the
    true mass), APS propellant; the insertion orbit and (mode a) the predicted miss in the title."""
    t = np.asarray(tel["time_s"])
    ph = np.asarray(tel["lgc.ascent_phase"])
    on = (ph > 0.5) & (ph < 3.5)
    t0 = float(t[np.argmax(ph > 0.5)])
    r = np.stack([np.asarray(tel[f"true.position_{a}_m"]) for a in "xyz"], -1)
    v = np.stack([np.asarray(tel[f"true.velocity_{a}_mps"]) for a in "xyz"], -1)
    up = r / np.linalg.norm(r, axis=-1, keepdims=True)
    vr = np.sum(v * up, -1)
    vh = np.linalg.norm(v - vr[:, None] * up, axis=-1)
    m = np.asarray(tel["true.mass_kg"])
    thrust = np.asarray(tel["aps.thrust_n"])
    mdot = -np.gradient(m, t)
    with np.errstate(divide="ignore", invalid="ignore"):
        ve_true = np.where((thrust > 1000.0) & (mdot > 0), thrust / mdot, np.nan)
        tau_true = np.where((thrust > 1000.0) & (mdot > 0), m / mdot, np.nan)
    fit = np.asarray(tel["lgc.ascent_fit_ok"]) > 0.5
    x = t - t0
    fig, axes = plt.subplots(4, 2, figsize=(11, 11), sharex=True)
    ax = axes.flat
    ax[0].plot(x, np.asarray(tel["true.altitude_m"]) / FT / 1000.0)
    ax[0].set_ylabel("altitude (kft)")
    ax[1].plot(x, vr / FT)
    ax[1].set_ylabel("ḣ (ft/s)")
    ax[2].plot(x, vh / FT)
    ax[2].set_ylabel("inertial horizontal speed (ft/s)")
    ax[3].plot(x, series(tel, "true.pitch_deg"))
    ax[3].set_ylabel("pitch from LVLH (deg)")
    ax[4].plot(x, np.where(on, tel["lgc.tgo_s"], np.nan), label="T_GO (s)")
    ax[4].plot(x, np.where(on, tel["lgc.ascent_v_g_mps"], np.nan) / 10.0, label="|V_G| / 10 (m/s)")
    ax[4].legend(fontsize=8)
    ax[5].plot(x, np.where(on & fit, tel["lgc.ascent_ve_mps"], np.nan), label="V_e fitted (N-43)")
    ax[5].plot(x, ve_true, "k:", label="V_e true (F / total flow)")
    ax[5].set_ylabel("m/s")
    ax[5].legend(fontsize=8)
    ax[6].plot(x, np.where(on & fit, tel["lgc.ascent_tau_s"], np.nan), label="τ fitted")
    ax[6].plot(x, tau_true, "k:", label="τ true (m / ṁ)")
    ax[6].set_ylabel("s")
    ax[6].legend(fontsize=8)
    ax[7].plot(x, tel["aps.propellant_kg"])
    ax[7].set_ylabel("APS propellant (kg)")
    for a in ax:
        a.grid(True, alpha=0.3)
    for a in axes[-1]:
        a.set_xlabel("time from ignition (s)")
    title = "Powered ascent"
    if summary and "insertion_periapsis_altitude_m" in summary:
        title += (f": insertion orbit {summary['insertion_apoapsis_altitude_m'] / 1852.0:.1f} × "
                  f"{summary['insertion_periapsis_altitude_m'] / 1852.0:.1f} nmi")
    if summary and "intercept_miss_m" in summary:
        title += f", predicted miss at T_I {summary['intercept_miss_m']:.0f} m"
    fig.suptitle(title)
    fig.tight_layout()
    p = out_dir / "ascent.png"
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return p


def _is_descent(tel: dict, summary: dict | None) -> bool:
    """A powered descent (not the DOI program): the summary has its figures, or (no summary)
    the guidance reached a descent phase."""
    if summary is not None:
        return "pdi_time_s" in summary
    ph = np.asarray(tel["lgc.phase"])
    return bool(np.any((ph >= 1.0) & (ph <= 5.0)))


_PHASE_NAMES = {1: "braking", 2: "visibility", 3: "hover approach", 4: "vertical descent", 5: "touchdown"}


def descent_figure(tel: dict, out_dir: Path, site_lat_deg: float | None = None,
                   site_lon_deg: float | None = None) -> Path:
    """Powered descent: altitude (true and LGC), altitude rate, speed, throttle, pitch, mass and
    ΔH (LR − IMU) against time with the guidance phase switches marked, and the last part of the
    ground track on a local map (metres from the touchdown point, or from the site if given)."""
    t = np.asarray(tel["time_s"])
    ph = np.asarray(tel["lgc.phase"])
    switches = [(t[i], int(ph[i])) for i in range(1, len(ph)) if ph[i] != ph[i - 1] and int(ph[i]) in _PHASE_NAMES]
    panels = [
        ("Altitude", "km", [("true.altitude_m", 1e-3, "true"), ("lgc.altitude_m", 1e-3, "LGC")]),
        ("Altitude rate", "m/s", [("true.altitude_rate_mps", 1.0, "true"), ("lgc.altitude_rate_mps", 1.0, "LGC")]),
        ("Speed", "m/s", [("true.horizontal_speed_mps", 1.0, "horizontal"),
                          ("true.inertial_speed_mps", 1.0, "inertial")]),
        ("DPS throttle", "% of rated thrust", [("dps.throttle", 100.0, "actual"),
                                               ("lgc.throttle_command", 100.0, "LGC command")]),
        ("Pitch (unwrapped)", "deg", [("true.pitch_deg", 1.0, "pitch"), ("true.tilt_deg", 1.0, "tilt from vertical")]),
        ("Mass", "kg", [("true.mass_kg", 1.0, "mass"), ("dps.propellant_kg", 1.0, "DPS propellant")]),
        ("ΔH = LR − IMU", "m", [("lr.delta_h_m", 1.0, "ΔH")]),
    ]
    fig, axes = plt.subplots(4, 2, figsize=(11, 12))
    flat = list(axes.flat)
    t_pdi = pdi_time(tel)
    for ax, (title, unit, panel) in zip(flat, panels):
        for name, scale, label in panel:
            if name in tel:
                ax.plot(t, series(tel, name, scale), label=label, lw=1.0)
        for ts, code in switches:
            ax.axvline(ts, color="grey", ls=":", lw=0.8)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel(unit, fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("time from epoch (s)", fontsize=8)
    if t_pdi is not None:
        _milestones(flat[0], flat[1], t_pdi)
    for ax in flat[:-1]:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    if switches:
        top = flat[0]
        for ts, code in switches:
            top.text(ts, top.get_ylim()[1], _PHASE_NAMES[code], rotation=90, fontsize=7, va="top")
    ax = flat[-1]
    lat = np.radians(np.asarray(tel["true.latitude_deg"]))
    lon = np.radians(np.asarray(tel["true.longitude_deg"]))
    lat0 = np.radians(site_lat_deg) if site_lat_deg is not None else lat[-1]
    lon0 = np.radians(site_lon_deg) if site_lon_deg is not None else lon[-1]
    from lemsim.world.moon import RADIUS_M

    east = (lon - lon0) * np.cos(lat0) * RADIUS_M
    north = (lat - lat0) * RADIUS_M
    near = np.hypot(east, north) < 3000.0
    ax.plot(east[near], north[near], lw=1.0, label="track")
    ax.plot(east[-1:], north[-1:], "rs" if _landed(tel) else "rx", label="touchdown" if _landed(tel) else "end")
    ax.plot([0.0], [0.0], "k+", ms=12, label="target" if site_lat_deg is not None else "origin")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("Touchdown, local map" if _landed(tel) else "End of the run, local map", fontsize=10)
    ax.set_xlabel("east (m)", fontsize=8)
    ax.set_ylabel("north (m)", fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fixed_layout(fig, left=0.075, right=0.98, bottom=0.05, top=0.97, wspace=0.24, hspace=0.35)
    p = out_dir / "descent.png"
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return p


def _milestones(ax_alt, ax_rate, t_pdi: float) -> None:
    """Apollo 11's powered-descent milestones (APOLLO11_MILESTONES) on the altitude (km) and
    altitude-rate (m/s) panels, placed at PDI + their time."""
    first = True
    for name, dt, h_ft, hdot_fps in APOLLO11_MILESTONES:
        tt = t_pdi + dt
        kw = dict(color="k", marker="D", ms=4, ls="none", label="Apollo 11" if first else None)
        if h_ft is not None:
            ax_alt.plot([tt], [h_ft * FT * 1e-3], **kw)
            ax_alt.annotate(name, (tt, h_ft * FT * 1e-3), textcoords="offset points", xytext=(4, 4), fontsize=6)
        if hdot_fps is not None:
            ax_rate.plot([tt], [hdot_fps * FT], **kw)
            ax_rate.annotate(name, (tt, hdot_fps * FT), textcoords="offset points", xytext=(4, -8), fontsize=6)
        first = False


def html_report(summary: dict, figure_paths: list[Path], out_path: Path, description: str = "") -> Path:
    """One page: the summary table (with units) and the figures, the most telling first."""
    from lemsim.analysis.summary import format_value, unit_of

    rows = "\n".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(format_value(v))}</td>"
                     f"<td>{html.escape(unit_of(k))}</td></tr>" for k, v in summary.items())
    imgs = "\n".join(f'<img src="{html.escape(p.name)}" alt="{html.escape(p.stem)}">' for p in figure_paths)
    alt_ft = summary.get("final_altitude_m")
    extra = f"<p>Final altitude {alt_ft / FT:,.0f} ft.</p>" if isinstance(alt_ft, float) else ""
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>lemsim — {html.escape(str(summary.get('scenario')))}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto}}table{{border-collapse:collapse}}
th,td{{border:1px solid #ccc;padding:3px 8px;text-align:left}}img{{max-width:100%;margin:1em 0}}</style>
</head><body>
<h1>lemsim run: {html.escape(str(summary.get('scenario')))}</h1>
<p>{html.escape(description)}</p>{extra}
<table>{rows}</table>
{imgs}
<p><small>Telemetry: telemetry.parquet (channels in docs/telemetry.md). Summary: summary.json.</small></p>
</body></html>
"""
    out_path.write_text(page)
    return out_path


def write_summary(summary: dict, out_path: Path) -> Path:
    """summary.json as strict JSON (non-finite numbers are null)."""
    from lemsim.analysis.summary import to_json

    out_path.write_text(to_json(summary))
    return out_path
