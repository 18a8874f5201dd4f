"""Alignment procedure driver: the crew, the AOT, the LGC and the IMU around the jitted step.

A Python loop around one compiled function, ``window(params, state, inputs)``, which runs one
telemetry record's worth of base frames (``frames_per_record``) as a ``lax.scan`` of
:func:`lemsim.sim.step.step` and returns, besides the new state and the record's telemetry, a small
per-frame record (time, attitude, body rate, IMU gimbal angles and CDU counters, align-busy flags).
The host keeps those per-frame records, so the crew model can mark at any frame "from the true
state" without per-frame round trips; everything else stays on the device.

Procedure (``[alignment]``, :class:`lemsim.sim.scenario_alignment.AlignmentSection`):

1. The crew chooses a star pair (``lgc.crew_aot.choose_star_pair``) from the AOT field model
   (``pgns.aot.field_view``: in a detent's field on the surface; anywhere clear of the Sun, the
   Earth and the lunar horizon in free fall) and enters the detent.
2. Sightings, ``sightings_per_star`` per star, averaged:

   * surface: the reticle is set on the star with the X_T hair (γ read, MARK) then with the
     spiral (θ_s read, MARK); the LGC takes d' at the second MARK (Q-20a, Q-20b, q-6, q-7, Q-31);
   * free fall, fine technique: the LEM is manoeuvred so that the star, drifting with the body
     rate the scenario gives, will cross the X'_T and then the Y'_T hair ``mark_lead_s`` later; the
     crew sets the reticle at 45° to the drift and marks each crossing; the LGC takes d' at each
     MARK (Q-21 … Q-24);
   * free fall, coarse technique (``coarse_first``, or a star that does not drift): the star is
     manoeuvred onto the cross-hair centre and marked, γ = δ = 0 (Q-31).

   The manoeuvre: the procedure does not fly it with the DAP (``lgc/autopilot.py``); the driver
   sets the attitude quaternion between two windows to the manoeuvre's end state — the star where
   the crew wants it, the roll about the line of sight chosen to keep the IMU middle gimbal
   smallest — and keeps the body rate, which then stands for the residual drift of attitude hold:
   the vehicle coasts torque-free. (The seed's fine align is made "as the vehicle limit cycles" in
   attitude hold; with a steady drift the star trace is a line, which crosses both hairs once.)
3. The LGC forms S (Q-10 … Q-12) and S* (Q-32, Q-33), S** (Q-34) and the error angles (Q-35).
   Inside ``tolerance_arcsec`` on every axis: done. Otherwise coarse align (B335, L-30) when an
   angle exceeds ``coarse_threshold_deg`` (not twice running), else fine align (B399, L-31),
   through ``Inputs.imu``; the enable is held until the IMU's slew is no longer busy, then dropped
   for one window (the IMU latches the errors on the rising edge). Then the next round of
   sightings, which also verifies the last one.

:func:`run_alignment` returns the final state, the end reason, the telemetry (the scenario's
record rate) and a summary with the true misalignment before and after (total angle and per
axis), the stars and detents used, the marks and the time taken.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from lemsim import frames
from lemsim.lgc import alignment as lgc
from lemsim.lgc.crew_aot import CrewAot, CrewAotParams, choose_star_pair
from lemsim.pgns import aot
from lemsim.pgns.cdu import counts_to_angle
from lemsim.pgns.imu import ImuCommands, euler_angles, euler_dcm, rotation_vector
from lemsim.pytree import replace, replace_path
from lemsim.sim.run import initial_telemetry, locate_non_finite
from lemsim.sim.scenario_alignment import AlignmentSection
from lemsim.sim.state import Inputs
from lemsim.sim.step import step, telemetry
from lemsim.units import ARCSEC, DEG
from lemsim.world import ephemeris
from lemsim.world.moon import RADIUS_M
from lemsim.world.stars import load_catalogue, star_directions_m

MIN_DRIFT_RADPS = 2.0 * ARCSEC
"""Below this apparent star drift the free-fall sighting uses the centre technique."""


@functools.lru_cache(maxsize=8)
def window_function(frames_per_window: int) -> Callable:
    """jit(params, state, inputs) -> (state, per-frame record, telemetry at the window's end)."""

    def window(p, s, u):
        def body(st, _):
            st = step(p, st, u)
            rec = {
                "time_s": st.frame.astype(jnp.float64) * p.dt_s,
                "attitude_q": st.lem.attitude_q,
                "omega_body_radps": st.lem.omega_body_radps,
                "position_m": st.lem.position_m,
                "gimbal_rad": st.imu.gimbal_angles_rad,
                "cdu_counts": st.imu.cdu_counts,
                "coarse_busy": st.imu_out["imu.coarse_align_busy"],
                "fine_busy": st.imu_out["imu.fine_align_busy"],
            }
            return st, rec
        s, rec = jax.lax.scan(body, s, None, length=frames_per_window)
        return s, rec, telemetry(p, s)

    return jax.jit(window)


@dataclasses.dataclass
class AlignmentResult:
    state: object
    reason: str
    telemetry: dict | None
    summary: dict


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _rodrigues(axis, angle):
    """Active rotation matrix by ``angle`` about unit ``axis`` (v' = R v)."""
    k = _unit(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def _angle(a, b) -> float:
    return math.atan2(float(np.linalg.norm(np.cross(a, b))), float(np.dot(a, b)))


def pointing_attitude(body_from_m, star_m, target_body, platform_from_m, samples: int = 72):
    """The manoeuvre's end attitude: the star along ``target_body`` (body axes), with the roll about it
    chosen for the smallest IMU middle gimbal. Returns body_from_m."""
    g = np.asarray(body_from_m, float)
    b_cur = g @ star_m
    b_tgt = _unit(target_body)
    axis = np.cross(b_cur, b_tgt)
    ang = _angle(b_cur, b_tgt)
    a0 = _rodrigues(axis, ang) if np.linalg.norm(axis) > 1e-12 else np.eye(3)
    best, best_cost = None, None
    for beta in np.linspace(0.0, 2 * math.pi, samples, endpoint=False):
        g1 = _rodrigues(b_tgt, beta) @ a0 @ g
        d = g1 @ np.asarray(platform_from_m).T
        middle = abs(math.asin(max(-1.0, min(1.0, d[0, 1]))))
        cost = middle + 1e-3 * min(beta, 2 * math.pi - beta)
        if best_cost is None or cost < best_cost:
            best, best_cost = g1, cost
    u, _, vt = np.linalg.svd(best)
    return u @ vt


class _Driver:
    def __init__(self, built, section: AlignmentSection, sink, progress, stop=None):
        self.built, self.sec = built, section
        self.stop = stop
        scn = built.scenario
        self.landed = scn.initial.landed is not None
        if section.procedure == "surface" and not self.landed:
            raise lgc.AlignmentRefused("alignment.procedure = 'surface' needs the LEM landed ([initial.landed])")
        if section.procedure == "orbit" and self.landed:
            raise lgc.AlignmentRefused("alignment.procedure = 'orbit' needs the LEM in free fall "
                                       "([initial.orbit] or [initial.state], not [initial.landed])")
        p = built.params
        if section.imu_fine_slew_tolerance_arcsec is not None:
            p = replace_path(p, "imu.fine_tolerance_rad", [section.imu_fine_slew_tolerance_arcsec * ARCSEC] * 3)
        self.p, self.s = p, built.state
        self.dt = float(p.dt_s)
        self.fpw = built.config.frames_per_record
        self.fn = window_function(self.fpw)
        self.u = Inputs.none()
        self.sink, self.progress = sink, progress
        self.kept: list[dict] = []
        self.buffer: list[dict] = []
        self.duration = built.config.duration_s
        self.epoch = built.epoch
        self.aot = aot.AotParams.default()
        self.k_s = float(self.aot.spiral_constant_per_rad)
        self.cat = load_catalogue()
        self.stars_m = star_directions_m(self.epoch)
        self.crew = CrewAot(CrewAotParams(
            knob_reading_sigma_arcsec=section.knob_reading_sigma_arcsec,
            crosshair_sigma_arcsec=section.crosshair_sigma_arcsec,
            centre_sigma_arcsec=section.centre_sigma_arcsec,
            mark_timing_sigma_s=section.mark_timing_sigma_s,
            reading_time_s=section.reading_time_s,
            star_change_time_s=section.star_change_time_s,
            mark_lead_s=section.mark_lead_s,
            mark_separation_s=section.mark_separation_s,
            guard_rad=section.star_separation_guard_deg * DEG), seed=section.seed)
        self.detents = [aot.detent_index(d) for d in section.detent_names()]
        self.refsmmat = np.asarray(self.s.refsmmat)
        self.frames: dict[str, list] = {}
        self.t = float(self.s.frame) * self.dt
        self._append_frames({"time_s": np.array([self.t]),
                             "attitude_q": np.asarray(self.s.lem.attitude_q)[None],
                             "omega_body_radps": np.asarray(self.s.lem.omega_body_radps)[None],
                             "position_m": np.asarray(self.s.lem.position_m)[None],
                             "gimbal_rad": np.asarray(self.s.imu.gimbal_angles_rad)[None],
                             "cdu_counts": np.asarray(self.s.imu.cdu_counts)[None],
                             "coarse_busy": np.zeros(1), "fine_busy": np.zeros(1)})
        self._cache = None
        self.marks: list[dict] = []
        self.rounds: list[dict] = []
        self.requested = None
        if section.stars is not None:
            self.requested = [self.cat.index(n) for n in section.stars]

    # --- running the vehicle -----------------------------------------------------------------
    def _append_frames(self, rec):
        for k, v in rec.items():
            self.frames.setdefault(k, []).append(np.asarray(v))
        self._cache = None

    def _frames(self):
        if self._cache is None:
            self._cache = {k: np.concatenate(v) for k, v in self.frames.items()}
        return self._cache

    def _emit(self, tel, force=False):
        if tel is not None:
            self.buffer.append({k: np.atleast_1d(np.asarray(v)) for k, v in tel.items()})
        if self.buffer and (force or len(self.buffer) >= 200):
            chunk = {k: np.concatenate([b[k] for b in self.buffer]) for k in self.buffer[0]}
            self.buffer = []
            (self.sink if self.sink is not None else self.kept.append)(chunk)

    def window(self):
        if self.stop is not None and self.stop():
            raise _Interrupted()
        s0 = self.s
        self.s, rec, tel = self.fn(self.p, self.s, self.u)
        rec = jax.device_get(rec)
        tel = jax.device_get(tel)
        if not all(np.all(np.isfinite(v)) for v in tel.values()):
            err = locate_non_finite(self.p, s0, self.u, self.fpw)
            if err is not None:
                raise err
        self._append_frames(rec)
        self._emit(tel)
        self.t = float(rec["time_s"][-1])
        if self.progress is not None:
            self.progress(min(self.t, self.duration))
        if self.t > self.duration + 1e-9:
            raise _OutOfTime()
        return rec

    def advance_to(self, t_target: float):
        while self.t < t_target - 1e-9:
            self.window()

    def frame_at(self, t: float) -> int:
        f = self._frames()
        if t > self.t + 1e-9:
            self.advance_to(t)
            f = self._frames()
        return int(np.argmin(np.abs(f["time_s"] - t)))

    def body_from_m_at(self, i: int):
        return np.asarray(frames.quat_to_dcm(jnp.asarray(self._frames()["attitude_q"][i])))

    def lgc_body_from_platform(self, i: int):
        """d' as the LGC reads it at frame i: from the CDU counters (or the analog angles)."""
        f = self._frames()
        ang = counts_to_angle(jnp.asarray(f["cdu_counts"][i])) if self.sec.use_cdu_counts else jnp.asarray(f["gimbal_rad"][i])
        return np.asarray(euler_dcm(ang))

    def sun_earth(self):
        ep = self.epoch.plus(self.t)
        return (ephemeris.sun_position_m(ep, m_epoch=self.epoch),
                ephemeris.earth_position_m(ep, m_epoch=self.epoch))

    def set_attitude(self, body_from_m):
        lem = replace(self.s.lem, attitude_q=frames.dcm_to_quat(jnp.asarray(body_from_m)))
        self.s = replace(self.s, lem=lem)

    def align(self, kind: str, errors):
        e = jnp.asarray(np.asarray(errors, np.float64))
        on = jnp.asarray(np.float64(1.0))
        cmd = ImuCommands.default()
        if kind == "coarse":
            cmd = replace(cmd, coarse_align_enable=on, coarse_align_errors_rad=e)
            busy_key = "coarse_busy"
        else:
            cmd = replace(cmd, fine_align_enable=on, fine_align_errors_rad=e)
            busy_key = "fine_busy"
        t0 = self.t
        self.u = replace(Inputs.none(), imu=cmd)
        try:
            while self.window()[busy_key][-1] > 0.5:
                pass
        finally:
            self.u = Inputs.none()
        self.window()            # enable low for a window: the next alignment is a rising edge
        return self.t - t0

    # --- truth ----------------------------------------------------------------------------------
    def truth(self):
        q = np.asarray(self.s.imu.platform_from_desired)
        v = np.asarray(rotation_vector(jnp.asarray(q))) / ARCSEC
        e = np.asarray(euler_angles(jnp.asarray(q.T))) / ARCSEC
        return {"total": float(np.linalg.norm(v)), "xyz": v, "euler": e}

    # --- star choice ---------------------------------------------------------------------------
    def candidates(self):
        i = self.frame_at(self.t)
        g = self.body_from_m_at(i)
        r = self._frames()["position_m"][i]
        sun, earth = self.sun_earth()
        out = []
        if self.sec.procedure == "surface":
            half = float(self.aot.field_half_angle_rad)
            for q in self.detents:
                v = aot.field_view(self.aot, q, jnp.asarray(g), jnp.asarray(self.stars_m), jnp.asarray(r),
                                   jnp.asarray(sun), jnp.asarray(earth))
                usable = np.asarray(v.usable)
                for k in np.flatnonzero(usable):
                    out.append({"index": int(k), "detent": q, "quality": 1.0 - float(v.delta_rad[k]) / half})
        else:
            ok = np.asarray(aot.sky_clear(self.aot, jnp.asarray(self.stars_m), jnp.asarray(r),
                                          jnp.asarray(sun), jnp.asarray(earth)))
            nadir = -_unit(r)
            disc = math.asin(min(1.0, RADIUS_M / float(np.linalg.norm(r))))
            for k in np.flatnonzero(ok):
                above_horizon = _angle(self.stars_m[k], nadir) - disc
                out.append({"index": int(k), "detent": self.detents[0],
                            "quality": min(1.0, max(0.0, above_horizon / (60.0 * DEG)))})
        return out, g, r, sun, earth

    def choose_pair(self):
        cands, g, r, sun, earth = self.candidates()
        if self.requested is not None:
            pair = []
            for k in self.requested:
                mine = [c for c in cands if c["index"] == k]
                if not mine:
                    self._refuse_not_visible(k, g, r, sun, earth)
                pair.append(max(mine, key=lambda c: c["quality"]))
            names = tuple(self.cat.name[k] for k in self.requested)
            lgc.check_star_pair(self.stars_m[pair[0]["index"]], self.stars_m[pair[1]["index"]],
                                self.crew.p.guard_rad, names)
            return pair
        pair = choose_star_pair(self.stars_m, cands, self.crew.p.guard_rad, vmag=self.cat.vmag)
        if pair is None:
            raise lgc.AlignmentRefused(
                f"no usable star pair: {len(cands)} star(s) usable in the "
                f"{', '.join(aot.DETENT_NAMES[q] for q in self.detents)} detent(s), none two of them "
                f"≥ {math.degrees(self.crew.p.guard_rad):.0f}° apart")
        return list(pair)

    def _refuse_not_visible(self, k, g, r, sun, earth):
        name = self.cat.name[k]
        if self.sec.procedure == "surface":
            for q in self.detents:
                v = aot.field_view(self.aot, q, jnp.asarray(g), jnp.asarray(self.stars_m), jnp.asarray(r),
                                   jnp.asarray(sun), jnp.asarray(earth))
                try:
                    aot.require_visible(v, k, name, q)
                except aot.StarNotVisible as exc:
                    last = exc
            raise last
        raise aot.StarNotVisible(f"star {name!r} cannot be sighted now: it is too near the Sun or the "
                                 f"Earth, or below the lunar horizon")

    # --- sightings -----------------------------------------------------------------------------
    def _mark(self, **kw):
        kw.setdefault("round", len(self.rounds) + 1)
        self.marks.append(kw)

    def sight_surface(self, cand, first: bool):
        k, q = cand["index"], cand["detent"]
        h = np.asarray(aot.telescope_from_body(self.aot, q))
        rt = self.crew.p.reading_time_s
        t_start = self.t + (self.crew.p.star_change_time_s if first else 0.0)
        t1 = t_start + rt
        i1 = self.frame_at(t1)
        s1 = h @ self.body_from_m_at(i1) @ self.stars_m[k]
        t2 = self._frames()["time_s"][i1] + rt
        i2 = self.frame_at(t2)
        s2 = h @ self.body_from_m_at(i2) @ self.stars_m[k]
        gamma, theta_s = self.crew.surface_readings(s1, s2, self.k_s)
        i2m = self.frame_at(self._frames()["time_s"][i2] + self.crew.timing_error_s())
        d = self.lgc_body_from_platform(i2m)
        r_p = np.asarray(lgc.surface_star_platform(gamma, theta_s, jnp.asarray(h), jnp.asarray(d), self.k_s))
        name, det = self.cat.name[k], aot.DETENT_NAMES[q]
        f = self._frames()
        self._mark(star=name, detent=det, kind="cross hair", time_s=float(f["time_s"][i1]),
                   reading_deg=math.degrees(gamma))
        self._mark(star=name, detent=det, kind="spiral", time_s=float(f["time_s"][i2m]),
                   reading_deg=math.degrees(theta_s))
        return r_p

    def _drift_in_telescope(self, h):
        w_t = h @ np.asarray(self.s.lem.omega_body_radps)
        return np.array([-w_t[1], w_t[0]])

    def sight_free_fall(self, cand, first: bool, centre: bool):
        k, q = cand["index"], cand["detent"]
        name, det = self.cat.name[k], aot.DETENT_NAMES[q]
        h = np.asarray(aot.telescope_from_body(self.aot, q))
        if first:
            self.advance_to(self.t + self.crew.p.star_change_time_s)
        v = self._drift_in_telescope(h)
        speed = float(np.linalg.norm(v))
        lead, sep = self.crew.p.mark_lead_s, self.crew.p.mark_separation_s
        still = speed < MIN_DRIFT_RADPS and not centre
        centre = centre or still
        if centre:
            # the star where the crew believes it is centred, drifting on from there
            target_xy = self.crew.centre_error_rad(on_both_hairs=still) - v * lead
            gamma_true = 0.0
        else:
            gamma_true = self.crew.reticle_angle_for_drift(v)
            c = speed / math.sqrt(2.0)
            t_x, t_y = lead - 0.5 * sep, lead + 0.5 * sep
            p_ret = np.array([-c * t_y, -c * t_x])            # x' crosses 0 at t_y, y' at t_x
            cg, sg = math.cos(gamma_true), math.sin(gamma_true)
            target_xy = np.array([cg * p_ret[0] - sg * p_ret[1], sg * p_ret[0] + cg * p_ret[1]])
        s_t = _unit([target_xy[0], target_xy[1], 1.0])
        i0 = self.frame_at(self.t)
        g_new = pointing_attitude(self.body_from_m_at(i0), self.stars_m[k], h.T @ s_t,
                                  np.asarray(self.s.imu.platform_from_m))
        self.set_attitude(g_new)
        t_man = self.t
        # the crew sees the star where it is, after the manoeuvre
        r = np.asarray(self.s.lem.position_m)
        sun, earth = self.sun_earth()
        view = aot.field_view(self.aot, q, jnp.asarray(g_new), jnp.asarray(self.stars_m), jnp.asarray(r),
                              jnp.asarray(sun), jnp.asarray(earth))
        aot.require_visible(view, k, name, q)
        if centre:
            i = self.frame_at(t_man + lead + self.crew.timing_error_s())
            d = self.lgc_body_from_platform(i)
            self._mark(star=name, detent=det, kind="centre (no drift)" if still else "centre",
                       time_s=float(self._frames()["time_s"][i]))
            return np.asarray(lgc.centre_star_platform(jnp.asarray(h), jnp.asarray(d)))
        gamma_read = (gamma_true + self.crew.knob_error_rad()) % (2 * math.pi)
        h_star = np.asarray(lgc.telescope_from_reticle(gamma_true))
        pairs = []
        t_end = t_man + lead + sep + 5.0 + 5.0 * self.crew.p.mark_timing_sigma_s
        for _ in range(3):
            self.advance_to(t_end)
            f = self._frames()
            sel = f["time_s"] >= t_man - 1e-9
            ts = f["time_s"][sel]
            gs = np.asarray(frames.quat_to_dcm(jnp.asarray(f["attitude_q"][sel])))
            s_ret = np.einsum("ij,njk,k->ni", h_star.T @ h, gs, self.stars_m[k])
            pairs = self.crew.fine_mark_pairs(ts, s_ret, 1, t_start=t_man + 1.0)
            if pairs and pairs[0][1] <= self.t:
                break
            t_end += lead
        if not pairs:
            raise lgc.AlignmentRefused(f"star {name!r} did not cross both cross hairs in the {det} detent")
        t_xm, t_ym = pairs[0]
        ix, iy = self.frame_at(t_xm), self.frame_at(t_ym)
        u_x = lgc.reticle_to_platform(jnp.asarray(self.lgc_body_from_platform(ix)), jnp.asarray(h), gamma_read)
        u_y = lgc.reticle_to_platform(jnp.asarray(self.lgc_body_from_platform(iy)), jnp.asarray(h), gamma_read)
        r_p, mu_f = lgc.fine_star_platform(u_x, u_y)
        lgc.check_fine_pair(float(mu_f), name=name)
        f = self._frames()
        self._mark(star=name, detent=det, kind="X' hair", time_s=float(f["time_s"][ix]),
                   reticle_angle_deg=math.degrees(gamma_read))
        self._mark(star=name, detent=det, kind="Y' hair", time_s=float(f["time_s"][iy]),
                   reticle_angle_deg=math.degrees(gamma_read))
        return np.asarray(r_p)

    def measure_star(self, cand, technique):
        dirs = []
        n = 1 if technique == "centre" else self.sec.sightings_per_star
        for j in range(n):
            if technique == "surface":
                dirs.append(self.sight_surface(cand, first=(j == 0)))
            else:
                dirs.append(self.sight_free_fall(cand, first=(j == 0), centre=(technique == "centre")))
        return np.asarray(lgc.average_directions(jnp.asarray(np.stack(dirs))))

    # --- the procedure ---------------------------------------------------------------------------
    def run(self):
        sec = self.sec
        before = self.truth()
        t_begin = self.t
        reason = "alignment not converged"
        last_kind = None
        used_stars, used_detents = [], []
        try:
            for rnd in range(sec.max_rounds):
                if sec.procedure == "surface":
                    technique = "surface"
                else:
                    technique = "centre" if (sec.coarse_first and rnd == 0) else "cross hairs"
                pair = self.choose_pair()
                r_p = [self.measure_star(c, technique) for c in pair]
                r_r = [self.refsmmat @ self.stars_m[c["index"]] for c in pair]
                names = tuple(self.cat.name[c["index"]] for c in pair)
                lgc.check_star_pair(r_r[0], r_r[1], self.crew.p.guard_rad, names)
                lgc.check_star_pair(r_p[0], r_p[1], self.crew.p.guard_rad, names)
                ang, _, mu, _ = lgc.alignment_errors(*(jnp.asarray(x) for x in (r_r[0], r_r[1], r_p[0], r_p[1])))
                ang = np.asarray(ang)
                for c in pair:
                    n, d = self.cat.name[c["index"]], aot.DETENT_NAMES[c["detent"]]
                    if n not in used_stars:
                        used_stars.append(n)
                    if d not in used_detents:
                        used_detents.append(d)
                rec = {"round": rnd + 1, "technique": technique, "stars": list(names),
                       "detents": [aot.DETENT_NAMES[c["detent"]] for c in pair],
                       "mu_s_deg": math.degrees(float(mu)), "time_s": self.t,
                       "measured_error_angles_arcsec": [float(a / ARCSEC) for a in ang],
                       "true_misalignment_arcsec": self.truth()["total"]}
                inside = bool(np.all(np.abs(ang) <= sec.tolerance_arcsec * ARCSEC))
                if inside:
                    rec["command"] = "none (inside tolerance)"
                    self.rounds.append(rec)
                    reason = "alignment complete"
                    break
                big = float(np.max(np.abs(ang))) > sec.coarse_threshold_deg * DEG
                kind = "coarse" if (big and last_kind != "coarse") else "fine"
                rec["command"] = f"{kind} align"
                rec["slew_time_s"] = self.align(kind, ang)
                last_kind = kind
                self.rounds.append(rec)
        except _Interrupted:
            reason = "interrupted"
        except _OutOfTime:
            reason = "end time"
        self._emit(None, force=True)
        after = self.truth()
        return self._summary(before, after, t_begin, reason, used_stars, used_detents)

    def _summary(self, before, after, t_begin, reason, used_stars, used_detents):
        g = np.asarray(frames.quat_to_dcm(self.s.lem.attitude_q))
        g_lgc = np.asarray(euler_dcm(self.s.imu.gimbal_angles_rad)) @ self.refsmmat
        knowledge = np.asarray(rotation_vector(jnp.asarray(g_lgc @ g.T)))
        out = {
            "alignment_procedure": self.sec.procedure,
            "alignment_end": reason,
            "alignment_converged": reason == "alignment complete",
            "misalignment_before_arcsec": before["total"],
            "misalignment_after_arcsec": after["total"],
        }
        for i, a in enumerate("xyz"):
            out[f"misalignment_before_{a}_arcsec"] = float(before["xyz"][i])
        for i, a in enumerate("xyz"):
            out[f"misalignment_after_{a}_arcsec"] = float(after["xyz"][i])
        for i, a in enumerate(("theta", "psi", "phi")):
            out[f"error_angle_before_{a}_arcsec"] = float(before["euler"][i])
        for i, a in enumerate(("theta", "psi", "phi")):
            out[f"error_angle_after_{a}_arcsec"] = float(after["euler"][i])
        out.update({
            "stars_used": used_stars,
            "detents_used": used_detents,
            "marks": len(self.marks),
            "alignment_rounds": len(self.rounds),
            "alignment_time_s": self.t - t_begin,
            "attitude_knowledge_error_arcsec": float(np.linalg.norm(knowledge) / ARCSEC),
            "mark_log": self.marks,
            "round_log": self.rounds,
        })
        return out


class _OutOfTime(Exception):
    pass


class _Interrupted(Exception):
    """A stop request (SIGINT/SIGTERM): the procedure ends where it is."""


def run_alignment(built, section: AlignmentSection | None = None, *, sink: Callable[[dict], None] | None = None,
                  progress: Callable[[float], None] | None = None,
                  stop: Callable[[], bool] | None = None) -> AlignmentResult:
    """Run the ``[alignment]`` procedure of a built scenario (or ``section``) to its end.

    ``sink(records)`` receives telemetry chunks as :func:`lemsim.sim.run.run` gives them; without a
    sink the telemetry is returned. ``stop()`` is asked before each window; true ends the
    procedure with reason ``"interrupted"``. Raises :class:`lemsim.lgc.alignment.AlignmentRefused` (or
    :class:`lemsim.pgns.aot.StarNotVisible`) with the reason when the crew cannot align as asked.
    """
    sec = section if section is not None else built.scenario.alignment
    if sec is None:
        raise ValueError("run_alignment needs an [alignment] section")
    drv = _Driver(built, sec, sink, progress, stop)
    first = {k: np.atleast_1d(np.asarray(v)) for k, v in initial_telemetry(drv.p, drv.s).items()}
    (sink if sink is not None else drv.kept.append)(first)
    summary = drv.run()
    tel = None
    if sink is None:
        tel = {k: np.concatenate([c[k] for c in drv.kept]) for k in drv.kept[0]}
    return AlignmentResult(state=drv.s, reason=summary["alignment_end"], telemetry=tel, summary=summary)


def alignment_figure(tel: dict, summary: dict, out_dir: Path) -> Path:
    """Misalignment (true, per axis) over the procedure, with the marks and the align commands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(tel["time_s"])
    fig, ax = plt.subplots(figsize=(9, 4))
    total = np.sqrt(sum(np.asarray(tel[f"imu.misalignment_{a}_arcsec"]) ** 2 for a in "xyz"))
    for a in "xyz":
        ax.plot(t, np.abs(np.asarray(tel[f"imu.misalignment_{a}_arcsec"])), lw=1, label=f"|{a}|")
    ax.plot(t, total, "k", lw=1.5, label="total")
    for m in summary.get("mark_log", []):
        ax.axvline(m["time_s"], color="0.7", lw=0.6, zorder=0)
    ax.axhline(100.0, color="r", ls="--", lw=0.8, label="100″ tolerance")
    ax.set_yscale("log")
    ax.set_xlabel("time from epoch (s)")
    ax.set_ylabel("platform misalignment (arcsec)")
    ax.set_title("Platform alignment (grey: marks)")
    ax.grid(True, alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    p = out_dir / "alignment.png"
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return p


__all__ = ["run_alignment", "AlignmentResult", "window_function", "pointing_attitude", "alignment_figure"]
