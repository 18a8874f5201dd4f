"""The run summary (``summary.json``): end reason, key figures, touchdown record.

Only the figures that mean something for the run are present: orbit elements when the LEM is
not on the surface, touchdown figures after a touchdown, powered-descent figures when the LGC
flew a powered descent. :func:`to_json` writes strict JSON (a non-finite number is ``null``);
:func:`unit_of` and :func:`format_value` give the units column and the printed values of the
summary table (integers as integers, never ``-0.000``).
"""

from __future__ import annotations

import json
import math

import numpy as np

from lemsim.lgc.conics import state_to_elements
from lemsim.sim.state import SimParams, SimState
from lemsim.units import FT

#: The LM landing gear's design touchdown envelope (NASA TN D-6850, W. F. Rogers, "Apollo
#: Experience Report: Lunar Module Landing Gear Subsystem", 1972): vertical velocity up to
#: 10 ft/s, horizontal velocity up to 4 ft/s, and the vehicle within 12° of the local vertical
#: (the design surface slope; here the tilt of the body X axis from the local vertical at
#: contact). A touchdown outside any of them is a crash (``gear_verdict``).
GEAR_LIMITS = {
    "touchdown_vertical_speed_mps": 10.0 * FT,
    "touchdown_horizontal_speed_mps": 4.0 * FT,
    "touchdown_tilt_deg": 12.0,
}


def gear_verdict(summary: dict) -> list[str] | None:
    """The touchdown figures of ``summary`` outside the gear's design limits (``GEAR_LIMITS``):
    an empty list for a landing within them, None when the summary has no touchdown."""
    if not all(k in summary for k in GEAR_LIMITS):
        return None
    return [k for k, lim in GEAR_LIMITS.items()
            if not (math.isfinite(float(summary[k])) and abs(float(summary[k])) <= lim)]


def end_reason(run_reason: str, summary: dict) -> str:
    """A run's end reason with the gear verdict: a touchdown outside the gear's limits is a
    ``"crash"`` — where the run stopped at it, and where it flew on to its end time after it (a
    whole mission keeps its landing's figures); otherwise the run's own (``touchdown``, ``DPS
    propellant out``, ``end time``, ``non-finite``, ``interrupted``)."""
    verdict = gear_verdict(summary)
    if not verdict:
        return run_reason
    landed = all(math.isfinite(float(summary[k])) for k in GEAR_LIMITS)   # a touchdown took place
    if run_reason == "touchdown" or (run_reason == "end time" and landed):
        return "crash"
    return run_reason


#: The telemetry channels :func:`summarize` reads, each as a whole series (the lowest altitude,
#: the ascent's lift-off and cut-off records) or its last record; a Monte Carlo keeps these of
#: every run (``analysis.montecarlo``), so its rows are the summaries of the runs' own records.
SUMMARY_CHANNELS = ("time_s", "true.altitude_m", "true.landed", "true.inertial_speed_mps", "true.delta_v_mps",
                    "true.mass_kg", "dps.propellant_kg", "aps.propellant_kg", "rcs.propellant_kg",
                    *(f"true.position_{a}_m" for a in "xyz"), *(f"true.velocity_{a}_mps" for a in "xyz"),
                    *(f"csm.position_{a}_m" for a in "xyz"), *(f"csm.velocity_{a}_mps" for a in "xyz"),
                    "csm.docking_target_range_m")


def _last(tel: dict) -> dict:
    """The last record of each of the ``SUMMARY_CHANNELS`` (a KeyError names one ``tel`` lacks)."""
    return {k: float(np.asarray(tel[k])[-1]) for k in SUMMARY_CHANNELS}


def summarize(scenario_name: str, epoch_utc: str, reason: str, tel: dict, p: SimParams,
              s: SimState) -> dict:
    """Figures a reader wants first, from the telemetry (its ``SUMMARY_CHANNELS``; others are
    not read) and the frozen touchdown record."""
    last = _last(tel)
    mu = float(p.mu_m3ps2)
    r = np.array([last[f"true.position_{a}_m"] for a in "xyz"])
    v = np.array([last[f"true.velocity_{a}_mps"] for a in "xyz"])
    out = {
        "scenario": scenario_name,
        "epoch_utc": epoch_utc,
        "end_reason": reason,
        "end_time_s": last["time_s"],
        "records": int(len(tel["time_s"])),
        "final_altitude_m": last["true.altitude_m"],
        "min_altitude_m": float(np.min(tel["true.altitude_m"])),
        "final_inertial_speed_mps": last["true.inertial_speed_mps"],
        "delta_v_mps": last["true.delta_v_mps"],
        "mass_kg": last["true.mass_kg"],
        "dps_propellant_left_kg": last["dps.propellant_kg"],
        "aps_propellant_left_kg": last["aps.propellant_kg"],
        "rcs_propellant_left_kg": last["rcs.propellant_kg"],
        "landed": bool(last["true.landed"] > 0.5),
    }
    if len(tel["true.landed"]) and np.all(np.asarray(tel["true.landed"]) > 0.5):
        del out["final_altitude_m"], out["min_altitude_m"]     # on the surface throughout
    if not out["landed"]:
        el = state_to_elements(r, v, mu)
        a, e = float(el.semi_major_axis_m), float(el.eccentricity)
        radius = float(p.terrain.reference_radius_m)
        if e < 1.0:
            out["periapsis_altitude_m"] = a * (1.0 - e) - radius
            out["apoapsis_altitude_m"] = a * (1.0 + e) - radius
        out["eccentricity"] = e
    td = s.touchdown
    t_td = float(td.time_s)
    mission = p.mission is not None and s.mission is not None      # a whole mission: the landing is kept
    if not math.isnan(t_td) and (reason == "touchdown" or mission):
        pos_td = [float(x) for x in np.asarray(td.position_s_m)]
        out.update({
            "touchdown_time_s": t_td,
            "touchdown_vertical_speed_mps": float(td.vertical_speed_mps),
            "touchdown_horizontal_speed_mps": float(td.horizontal_speed_mps),
            "touchdown_tilt_deg": math.degrees(float(td.tilt_rad)),
            # of the contact point (interpolated within its frame), on the host: the same bits
            # whatever batch the run flew in (a vectorised atan2 differs with the batch size)
            "touchdown_latitude_deg": math.degrees(math.atan2(pos_td[2], math.hypot(pos_td[0], pos_td[1]))),
            "touchdown_longitude_deg": math.degrees(math.atan2(pos_td[1], pos_td[0])),
        })
    if p.lgc is not None and s.lgc is not None and float(p.lgc.program) < 0.5 \
            and math.isfinite(float(s.lgc.pdi_time_s)):
        out.update(descent_figures(p, s, "touchdown" if mission else reason))
    if p.lgc is not None and s.lgc is not None and float(s.lgc.ascent.phase) > 0.5:
        out.update(ascent_figures(p, s, tel))
    if p.lgc is not None and s.lgc is not None and s.lgc.rendezvous is not None \
            and float(s.lgc.rendezvous.stage) > 0.5:
        out.update(rendezvous_figures(s, tel))
    if mission:
        out.update(mission_figures(s, out))
    verdict = gear_verdict(out)
    if verdict is not None:
        out["touchdown_within_gear_limits"] = not verdict
        if verdict:
            out["gear_limits_exceeded"] = verdict
    out["end_reason"] = end_reason(reason, out)          # a touchdown outside the gear's limits: "crash"
    return out



#: the ascent's cut-off record: the first ``CUTOFF_SETTLE_S`` (fifteen APS tail-off time
#: constants) after the LGC's cut-off signal, when the tail-off is over — in the derivative too:
#: 1 s (five) left 0.7 % of the thrust, whose remaining impulse F(t_k) τ moves with the cut-off
#: (its derivative F(t_k) δt_cut, 45 m of insertion apoapsis per σ of APS thrust in
#: benchmarks/ascent_dispersed.toml) while the runs' record moves with it on average
CUTOFF_SETTLE_S = 3.0


def ascent_records(t, ignition_time_s: float, cutoff_time_s: float,
                   settle_s: float = CUTOFF_SETTLE_S) -> tuple[int | None, int]:
    """(the cut-off record — the first ``settle_s`` after the cut-off signal, None when the run
    has none —, the record before ignition) of record times ``t``: where :func:`ascent_figures`
    and the sensitivity's figures (``analysis.sensitivity``) read the ascent."""
    t = np.asarray(t)
    after = np.nonzero(t >= cutoff_time_s + settle_s - 1e-9)[0] if math.isfinite(cutoff_time_s) else []
    i0 = int(np.searchsorted(t, ignition_time_s - 1e-9))
    return (int(after[0]) if len(after) else None), max(i0 - 1, 0)


def ascent_figures(p: SimParams, s: SimState, tel: dict, settle_s: float = CUTOFF_SETTLE_S) -> dict:
    """Powered-ascent figures (sheet N): lift-off (the first record off the surface), the LGC's
    ignition and cut-off-signal times, the burn time between them, and the cut-off state at the
    record of :func:`ascent_records`, the tail-off over: true altitude, inertial horizontal and
    radial speeds, the insertion orbit's apsides (two-body, μ of the truth's point mass, above the
    reference radius), the Δv of the burn (|F/m| dt from ignition) and the APS propellant left. In
    mode (a) the intercept time and the miss: the cut-off state propagated on its conic to T_I
    (Kepler) against the CSM."""
    from lemsim.lgc.kepler import kepler_universal
    from lemsim.vehicle.csm import csm_state_at

    a = s.lgc.ascent
    t = np.asarray(tel["time_s"])
    t_ign, t_cut = float(a.ignition_time_s), float(a.cutoff_time_s)
    out: dict = {"ignition_time_s": t_ign}
    pre = a.prelaunch
    if float(pre.ok) > 0.5:
        # program 2's pre-launch computations (lgc/ascent_prelaunch.py): the direct launch window
        deg = 180.0 / math.pi
        out.update({
            "launch_window_open_s": float(pre.window_open_s), "launch_window_close_s": float(pre.window_close_s),
            "launch_window_lead_min_deg": float(pre.lead_min_rad) * deg,
            "launch_window_lead_max_deg": float(pre.lead_max_rad) * deg,
            "planned_liftoff_time_s": float(pre.liftoff_time_s), "lead_angle_deg": float(pre.lead_angle_rad) * deg,
            "free_flight_angle_deg": float(pre.theta_ff_rad) * deg, "free_flight_time_s": float(pre.tff_s),
            "planned_delta_v_mps": float(pre.delta_v_mps), "planned_delta_v2_mps": float(pre.delta_v2_mps),
        })
    landed = np.asarray(tel["true.landed"]) > 0.5
    if landed.any():                                  # the first record off the surface after it
        k0 = int(np.argmax(landed))
        off = np.nonzero(~landed[k0:])[0]
        if off.size:
            out["liftoff_time_s"] = float(t[k0 + off[0]])
    if not math.isfinite(t_cut) or float(a.phase) < 3.5:
        return out
    out["cutoff_time_s"] = t_cut
    out["burn_time_s"] = t_cut - t_ign
    k, before_ignition = ascent_records(t, t_ign, t_cut, settle_s)
    if k is None:
        return out
    r = np.array([tel[f"true.position_{c}_m"][k] for c in "xyz"])
    v = np.array([tel[f"true.velocity_{c}_mps"][k] for c in "xyz"])
    up = r / np.linalg.norm(r)
    vr = float(v @ up)
    mu = float(p.mu_m3ps2)
    el = state_to_elements(r, v, mu)
    sma, e = float(el.semi_major_axis_m), float(el.eccentricity)
    radius = float(p.terrain.reference_radius_m)
    out.update({
        "cutoff_record_time_s": float(t[k]),
        "cutoff_altitude_m": float(tel["true.altitude_m"][k]),
        "cutoff_horizontal_speed_mps": float(np.linalg.norm(v - vr * up)),
        "cutoff_radial_speed_mps": vr,
        "insertion_apoapsis_altitude_m": sma * (1.0 + e) - radius,
        "insertion_periapsis_altitude_m": sma * (1.0 - e) - radius,
        "aps_propellant_left_kg": float(tel["aps.propellant_kg"][k]),
    })
    if t[0] <= t_ign + 1e-9:        # a run resumed after the ignition has no record before it
        out["burn_delta_v_mps"] = float(tel["true.delta_v_mps"][k] - tel["true.delta_v_mps"][before_ignition])
    t_i = float(a.planned_intercept_s)               # T_I in force (the window's or the pad load)
    if float(p.lgc.ascent.mode) > 0.5 and math.isfinite(t_i):
        r_ti, _ = kepler_universal(r, v, t_i - float(t[k]), mu)
        c_r, _ = csm_state_at(s.csm, t_i - float(s.csm.time_since_epoch_s), p.mu_m3ps2)
        out["intercept_time_s"] = t_i
        out["intercept_miss_m"] = float(np.linalg.norm(np.asarray(r_ti) - np.asarray(c_r)))
    return out


def mission_figures(s: SimState, out: dict) -> dict:
    """A whole mission (sim/mission.py): the surface stay (touchdown to lift-off, on the clock),
    the time skipped and the clock when it was skipped."""
    ms = s.mission
    fig = {"time_skipped_s": float(ms.time_offset_s)}
    if float(ms.skipped) > 0.5:
        fig["skip_start_time_s"] = float(ms.skip_start_s)
    if "touchdown_time_s" in out and "liftoff_time_s" in out:
        fig["surface_stay_s"] = out["liftoff_time_s"] - out["touchdown_time_s"]
    return fig


def unit_of(key: str) -> str:
    """The unit a summary field's name carries (``miss_m`` -> ``m``; none: empty)."""
    from lemsim.units import unit_of_name

    return "×" if key == "real_time_factor" else unit_of_name(key)


def format_value(v) -> str:
    """How the summary table prints a value: integers as integers, floats to 3 decimals with
    thousands separators, never ``-0.000``; lists and tables point to summary.json."""
    if isinstance(v, bool) or v is None:
        return {True: "yes", False: "no", None: "—"}[v]
    if isinstance(v, (int, np.integer)):
        return f"{int(v):,}"
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if not math.isfinite(v):
            return "—"
        text = f"{v:,.3f}"
        return text[1:] if text.startswith("-") and text.strip("-0.,") == "" else text
    if isinstance(v, list) and v and isinstance(v[0], dict):
        return f"({len(v)} entries in summary.json)"
    if isinstance(v, (list, tuple)):
        return ", ".join(format_value(x) for x in v)
    if isinstance(v, dict):
        return "(see summary.json)"
    return str(v)


def jsonable(v):
    """``v`` with numpy types made plain and non-finite floats made None (JSON ``null``)."""
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(float(v)) else None
    return v


def to_json(summary: dict) -> str:
    """Strict JSON of a summary (``allow_nan=False``: NaN and infinity are ``null``)."""
    return json.dumps(jsonable(summary), indent=2, allow_nan=False) + "\n"


def descent_figures(p: SimParams, s: SimState, reason: str) -> dict:
    """Powered-descent figures: PDI and touchdown times (from the scenario start), the miss of
    the touchdown point from the LGC's (final) target site along the site's downrange and
    crossrange axes (surface arc lengths), touchdown speeds and tilt (``dps_propellant_left_kg``
    and ``delta_v_mps`` come from the last telemetry record in :func:`summarize`).
    ``lgc_final_phase``: the guidance phase in the state the run ended with (``lgc.descent``
    ``PHASE_*``); a run that ends at its touchdown record ends in the phase it touched down in
    (4, vertical descent: the LGC counts the touchdown, 5, on its next cycle)."""
    out: dict = {
        "pdi_time_s": float(s.lgc.pdi_time_s),
        "lgc_final_phase": int(round(float(s.lgc.guidance.phase))),
    }
    td = s.touchdown
    if math.isnan(float(td.time_s)) or reason != "touchdown" or math.isnan(out["pdi_time_s"]):
        return out
    t_td = float(td.time_s)
    m = _touchdown_miss_jit(p, s)
    out.update({
        "touchdown_time_s": t_td,
        "pdi_to_touchdown_s": t_td - out["pdi_time_s"],
        "miss_downrange_m": float(m["miss_downrange_m"]),
        "miss_crossrange_m": float(m["miss_crossrange_m"]),
        "miss_m": float(m["miss_m"]),
        "touchdown_vertical_speed_mps": float(td.vertical_speed_mps),
        "touchdown_horizontal_speed_mps": float(td.horizontal_speed_mps),
        "touchdown_tilt_deg": math.degrees(float(td.tilt_rad)),
    })
    return out


def touchdown_miss(p: SimParams, s: SimState) -> dict:
    """The touchdown point's miss of the LGC's (final) target site, in jnp (differentiable: the
    sensitivity's figures): surface arc lengths along the site's downrange and crossrange axes,
    and the whole arc. The target is the guidance's (possibly redesignated) site taken to S at
    the touchdown time, through the REFSMMAT the landing was flown on (a whole mission realigns
    the platform on the surface: ``sim/mission.py``)."""
    import jax.numpy as jnp

    from lemsim.lgc import descent as dg
    from lemsim.world.moon import s_from_m_at

    td = s.touchdown
    t_td = jnp.asarray(td.time_s)
    site_g, g_from_site = dg.site_at(s.lgc.guidance, t_td)
    m_from_s = s_from_m_at(p.moon, t_td).T
    refsmmat = s.refsmmat if s.mission is None else s.mission.landing_refsmmat
    s_from_g = m_from_s.T @ jnp.asarray(refsmmat).T
    site_s = s_from_g @ site_g
    axes_s = s_from_g @ g_from_site                     # columns up, cross, down
    up = site_s / jnp.linalg.norm(site_s)
    pos = jnp.asarray(td.position_s_m)
    pos_u = pos / jnp.linalg.norm(pos)
    radius = p.terrain.reference_radius_m
    down_hat, cross_hat = axes_s[:, 2], axes_s[:, 1]
    ang = jnp.arctan2(jnp.linalg.norm(jnp.cross(up, pos_u)), jnp.dot(up, pos_u))
    horiz = pos_u - jnp.dot(pos_u, up) * up
    n = jnp.linalg.norm(horiz)
    dirn = horiz / jnp.where(n > 0, n, 1.0)
    return {"miss_downrange_m": ang * radius * jnp.dot(dirn, down_hat),
            "miss_crossrange_m": ang * radius * jnp.dot(dirn, cross_hat),
            "miss_m": ang * radius}


def _touchdown_miss_jit(p, s):
    import jax

    global _TOUCHDOWN_MISS
    if _TOUCHDOWN_MISS is None:
        _TOUCHDOWN_MISS = jax.jit(touchdown_miss)
    return _TOUCHDOWN_MISS(p, s)


_TOUCHDOWN_MISS = None


def rendezvous_figures(s: SimState, tel: dict) -> dict:
    """Program 3 (lgc/rendezvous.py): the end range and range rate from the true LEM and CSM
    states, the burns (time, commanded |V_G| and sensed |ΔV|), their sum and the RCS left."""
    last = _last(tel)
    r = np.array([last[f"true.position_{a}_m"] for a in "xyz"])
    v = np.array([last[f"true.velocity_{a}_mps"] for a in "xyz"])
    cr = np.array([last[f"csm.position_{a}_m"] for a in "xyz"])
    cv = np.array([last[f"csm.velocity_{a}_mps"] for a in "xyz"])
    rho, rho_dot = cr - r, cv - v
    rng = float(np.linalg.norm(rho))
    rs = s.lgc.rendezvous
    n = int(float(rs.n_log))
    t, cmd, dv = (np.asarray(x) for x in (rs.log_t_s, rs.log_dv_cmd_mps, rs.log_dv_mps))
    return {
        "final_range_m": rng,
        "final_range_rate_mps": float(rho @ rho_dot) / rng,
        "final_relative_speed_mps": float(np.linalg.norm(rho_dot)),
        "final_docking_target_range_m": float(last["csm.docking_target_range_m"]),
        "rendezvous_delta_v_mps": float(rs.total_dv_mps),
        "corrections": [{"time_s": float(t[i]), "delta_v_commanded_mps": float(cmd[i]),
                         "delta_v_mps": float(dv[i])} for i in range(n)],
        "rr_observations": int(float(rs.n_obs)),
    }
