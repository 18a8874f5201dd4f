"""The LM rendezvous radar (RR): shaft/trunnion antenna, CSM transponder, lock, measurements.

The seed sends the LOS range, range rate and angles to the rendezvous-radar sheet (F-10, F-20,
F-21, F-23; Section 1 data, seed lines 504–507) but the excerpt does not include that sheet, so
this model is built from the physics and public figures. Equation ids ``RR-n`` are this
project's labels (docs/equations.md, docs/rendezvous_derivation.md).

Antenna axes and the line of sight (RR-1)
-----------------------------------------
The antenna sits on a two-axis mount on the ascent stage. Luminary's RRNB routine
(LEM_GEOMETRY, Luminary 099 pp. 322–324 [LGC]) gives the boresight in navigation-base (body)
axes from the trunnion T and shaft S CDU angles as

    u_B(S, T) = (sin S cos T, −sin T, cos S cos T),                                  (RR-1)

so at S = T = 0 the antenna looks along body +Z (forward). The **shaft axis** is the
navigation-base +Y axis (fixed in the LM): S turns the boresight from +Z toward +X. The **trunnion
axis** is carried by the shaft: the antenna's x axis R(S) x̂ = (cos S, 0, −sin S) in body axes;
T turns the boresight out of the body X–Z plane toward −Y. As a frame rotation
(:mod:`lemsim.frames`, ``r_to = M r_from``): ``antenna_from_body = rot_x(T) rot_y(S)``, whose
third row is (RR-1). This is the J-63 optical head with (φ_LS, θ_LS) = (−T, −S):
``post_trunnion_dcm(−T, −S) @ ẑ = u_B``. Hence the pointing angles of a line of sight ρ_B come
from the one LOS-angle function :func:`lemsim.frames.los_azimuth_elevation` (A, E):

    T = −A(ρ_B),  S = −E(ρ_B)     (mode 1, |T| ≤ 90°).                                  (RR-2)

RRANGLES (same source) names this *mode 1* (|T| < 90°, arbitrary shaft); mode 2 is
S₂ = 180° + S₁, T₂ = 180° − T₁. Only mode 1 is modelled (the trunnion is held inside
``trunnion_limits_rad``, default ±90°).

Transponder, acquisition and lock (RR-3)
----------------------------------------
The CSM carries a transponder the RR locks onto (``transponder_on``, a truth switch). The
radar has *signal* while: the CSM lies inside the beam (angle between u_B and ρ_B ≤ half the
beam width; 3.5° beam [NASSP lm_rr.cpp, behaviour only]), the range is inside
[range_min, range_max] (80 ft [NASSP] and 400 n.mi, the LM RR's quoted maximum [secondary]),
|range rate| ≤ range_rate_max (chosen 5,000 ft/s), the segment LEM → CSM clears the Moon's
sphere (:func:`lemsim.world.moon.line_of_sight_clear`, the same test as B1118), the
transponder is on and the radar is not failed. While it has signal a lock timer runs; the
radar reports **data good** once it has run ``lock_time_s`` (range lock about 12 s after
frequency lock [NASSP, behaviour]). Any loss of signal resets the timer.

Antenna drive (RR-4)
--------------------
The drive runs every simulation frame (:func:`antenna_drive`; the executive's sensor stage),
as the real antenna's analog tracking loop runs continuously, while the LGC reads the radar
every 2 s (:func:`radar_reading`). ``RrCommand.auto_track`` 1: the antenna tracks the CSM (target = RR-2 angles) while it has
signal and slews to the designated angles (``shaft_rad``, ``trunnion_rad``: LGC designate)
otherwise; 0: designate only. Each axis moves toward its target by at most slew rate × dt
(HI 7°/s, LO 1.33°/s [NASSP]; ``slew_high`` picks), the shaft the short way round. The state
keeps the antenna angles, so the LEM's body rates appear as LOS motion in body axes that the
drive must follow.

Measurements (RR-5) and quantisation (RR-6)
-------------------------------------------
Range ρ_m = ρ (1 + k_ρ) + b_ρ + σ_ρ n, σ_ρ = σ₀ + f ρ; range rate ρ̇_m = ρ̇ (1 + k_ρ̇) + b_ρ̇ + σ_ρ̇ n
(ρ̇ = ρ · (v_C − v_L)/|ρ|, the transponder at the CSM's CG, the antenna at the LEM's);
shaft and trunnion = the antenna's CDU angles + bias + noise. The LGC reads range in counts of
9.38 ft and range rate in counts of −0.6278 ft/s [LGC] (../shared/REFERENCES.md) and the RR
CDUs like the IMU CDUs (``pgns.cdu.CDU_LSB_RAD``); the reading carries the counts and the values
they stand for (``quantize`` 0 gives continuous values). Readings that are not good are 0.
**Noise and accuracy figures were NOT FOUND** (TN D-6849 is unreadable in the sources at hand):
the σ defaults are chosen and stated on the fields; biases and scale errors default to 0.

Everything is jnp over pytrees; switches are array leaves (``failed``, ``transponder_on``,
``quantize``, ``auto_track``, ``slew_high``); jit-, vmap- and jacfwd-safe. The vector kernels
are the elementwise ones of :mod:`lemsim.numerics` so a vmapped batch equals runs one by one.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from lemsim.frames import los_azimuth_elevation, rot_x, rot_y, wrap_to_pi
from lemsim.numerics import dot3, matvec3, quantise_round
from lemsim.pgns.cdu import CDU_LSB_RAD, angle_to_counts, counts_to_angle
from lemsim.pytree import pytree_dataclass
from lemsim.sensors.landing_radar import _quantize, _wrap_key
from lemsim.units import DEG, FT, NMI
from lemsim.world.moon import RADIUS_M, line_of_sight_clear

Array = jnp.ndarray

#: LGC scale factors [LGC] (REFERENCES.md): ft per range count, ft/s per range-rate count.
RANGE_FT_PER_COUNT = 9.38
RANGE_RATE_FTPS_PER_COUNT = -0.6278


def _f(x) -> Array:
    return jnp.asarray(x, dtype=jnp.float64)


@pytree_dataclass
class RrParams:
    """Rendezvous-radar geometry, limits, scale factors, errors and switches (SI)."""

    beam_width_rad: Array
    """Full beam width; the CSM must be within half of it of the boresight (3.5° [NASSP])."""
    lock_time_s: Array
    """Signal time before data good (range lock ≈ 12 s [NASSP, behaviour])."""
    slew_rates_radps: Array
    """(2,) antenna slew rate LO, HI: 1.33°/s, 7°/s [NASSP]."""
    trunnion_limits_rad: Array
    """(2,) trunnion travel (mode 1, |T| ≤ 90°, RRANGLES [LGC]); the shaft is unlimited."""
    range_min_m: Array
    """Minimum range for lock (80 ft [NASSP])."""
    range_max_m: Array
    """Maximum range for lock (400 n.mi, the quoted LM RR maximum [secondary])."""
    range_rate_max_mps: Array
    """Largest |range rate| for lock (chosen 5,000 ft/s)."""
    moon_radius_m: Array
    """Sphere that blocks the line of sight (R_M [LGC])."""
    range_lsb_m: Array
    """Range count: 9.38 ft [LGC]."""
    range_rate_lsb_mps: Array
    """Range-rate count: −0.6278 ft/s [LGC]."""
    angle_lsb_rad: Array
    """RR CDU count (2π/2¹⁶, as the IMU CDUs)."""
    quantize: Array
    """1: counts as the LGC reads them; 0: continuous (analysis)."""
    range_noise_m: Array
    """1σ range noise floor (NOT FOUND; chosen 10 ft)."""
    range_noise_fraction: Array
    """1σ range noise proportional to range (NOT FOUND; chosen 0.05 %)."""
    range_rate_noise_mps: Array
    """1σ range-rate noise (NOT FOUND; chosen 0.25 ft/s)."""
    angle_noise_rad: Array
    """1σ noise on each of shaft and trunnion (NOT FOUND; chosen 1 mrad)."""
    range_bias_m: Array
    """Constant range bias (truth; default 0)."""
    range_rate_bias_mps: Array
    """Constant range-rate bias (truth; default 0)."""
    shaft_bias_rad: Array
    """Constant shaft-angle bias (truth; default 0)."""
    trunnion_bias_rad: Array
    """Constant trunnion-angle bias (truth; default 0)."""
    range_scale_error: Array
    """Range scale-factor error k_ρ (truth; default 0)."""
    range_rate_scale_error: Array
    """Range-rate scale-factor error k_ρ̇ (truth; default 0)."""
    transponder_on: Array
    """CSM transponder switch (1 on)."""
    failed: Array
    """Failure switch: 1 = radar failed, no signal, no data good, outputs 0."""

    @classmethod
    def default(cls) -> "RrParams":
        return cls(
            beam_width_rad=_f(3.5 * DEG),
            lock_time_s=_f(12.0),
            slew_rates_radps=_f([1.33 * DEG, 7.0 * DEG]),
            trunnion_limits_rad=_f([-90.0 * DEG, 90.0 * DEG]),
            range_min_m=_f(80.0 * FT),
            range_max_m=_f(400.0 * NMI),
            range_rate_max_mps=_f(5000.0 * FT),
            moon_radius_m=_f(RADIUS_M),
            range_lsb_m=_f(RANGE_FT_PER_COUNT * FT),
            range_rate_lsb_mps=_f(RANGE_RATE_FTPS_PER_COUNT * FT),
            angle_lsb_rad=_f(CDU_LSB_RAD),
            quantize=_f(1.0),
            range_noise_m=_f(10.0 * FT),
            range_noise_fraction=_f(0.0005),
            range_rate_noise_mps=_f(0.25 * FT),
            angle_noise_rad=_f(1.0e-3),
            range_bias_m=_f(0.0),
            range_rate_bias_mps=_f(0.0),
            shaft_bias_rad=_f(0.0),
            trunnion_bias_rad=_f(0.0),
            range_scale_error=_f(0.0),
            range_rate_scale_error=_f(0.0),
            transponder_on=_f(1.0),
            failed=_f(0.0),
        )


@pytree_dataclass
class RrState:
    """Antenna angles and the lock timer."""

    shaft_rad: Array
    trunnion_rad: Array
    lock_timer_s: Array

    @classmethod
    def initial(cls, shaft_rad=0.0, trunnion_rad=0.0) -> "RrState":
        return cls(shaft_rad=_f(shaft_rad), trunnion_rad=_f(trunnion_rad), lock_timer_s=_f(0.0))


@pytree_dataclass
class RrCommand:
    """The antenna command (from the LGC or the crew's mode switch)."""

    auto_track: Array
    """1: track the CSM while there is signal, else slew to the designated angles; 0: designate."""
    shaft_rad: Array
    """Designated shaft angle."""
    trunnion_rad: Array
    """Designated trunnion angle."""
    slew_high: Array
    """1: HI slew rate, 0: LO."""

    @classmethod
    def track(cls, shaft_rad=0.0, trunnion_rad=0.0) -> "RrCommand":
        return cls(auto_track=_f(1.0), shaft_rad=_f(shaft_rad), trunnion_rad=_f(trunnion_rad), slew_high=_f(1.0))


@pytree_dataclass
class RrReading:
    """One RR reading (measured fields 0 where not data good) and truth-side diagnostics."""

    range_m: Array                 # measured (quantised) range
    range_rate_mps: Array          # measured (quantised) range rate
    shaft_rad: Array               # measured shaft CDU angle, (−π, π]
    trunnion_rad: Array            # measured trunnion CDU angle
    range_counts: Array            # LGC counts (integer-valued)
    range_rate_counts: Array
    shaft_counts: Array            # CDU counts in [0, 2¹⁶)
    trunnion_counts: Array
    data_good: Array               # 0/1
    signal: Array                  # 0/1: in beam, in range, clear, transponder on, not failed
    in_beam: Array                 # 0/1
    los_clear: Array               # 0/1: the Moon does not block the LOS
    true_range_m: Array
    true_range_rate_mps: Array
    true_shaft_rad: Array          # mode-1 angles that put the boresight on the CSM (RR-2)
    true_trunnion_rad: Array
    off_boresight_rad: Array       # angle between the boresight and the CSM
    los_body: Array                # (3,) unit LOS to the CSM, body axes


# --- geometry ---------------------------------------------------------------------------------

def antenna_from_body(shaft_rad, trunnion_rad) -> Array:
    """``rot_x(T) rot_y(S)``: antenna axes from navigation-base axes (RR-1); row 3 is u_B."""
    return rot_x(trunnion_rad) @ rot_y(shaft_rad)


def boresight_body(shaft_rad, trunnion_rad) -> Array:
    """(RR-1) u_B = (sin S cos T, −sin T, cos S cos T) — Luminary's RRNB."""
    s, t = jnp.asarray(shaft_rad, jnp.float64), jnp.asarray(trunnion_rad, jnp.float64)
    return jnp.stack([jnp.sin(s) * jnp.cos(t), -jnp.sin(t), jnp.cos(s) * jnp.cos(t)], -1)


def pointing_angles(rho_body) -> Array:
    """(RR-2) mode-1 (shaft, trunnion) that put the boresight along ``rho_body``: (−E, −A)."""
    a_e = los_azimuth_elevation(rho_body)
    return jnp.stack([-a_e[..., 1], -a_e[..., 0]], -1)


def _angle_between(a, b):
    """Angle between two vectors by atan2(|a×b|, a·b) (accurate near 0; elementwise kernels)."""
    c = jnp.cross(a, b)
    return jnp.arctan2(jnp.sqrt(dot3(c, c)), dot3(a, b))


def _step_toward(x, target, max_step, wrap):
    d = target - x
    d = jnp.where(wrap, wrap_to_pi(d), d)
    return x + jnp.clip(d, -max_step, max_step)


# --- the update -------------------------------------------------------------------------------

def _link(p: RrParams, lem_r, lem_v, body_from_m, csm_r, csm_v):
    """Range, range rate, ρ in body axes, the aim angles (RR-2) and the link (RR-3 less the beam)."""
    rel = csm_r - lem_r
    rel_v = csm_v - lem_v
    rng = jnp.sqrt(dot3(rel, rel))
    rng_rate = dot3(rel, rel_v) / jnp.maximum(rng, 1e-9)
    rho_b = matvec3(body_from_m, rel)
    clear = line_of_sight_clear(lem_r, csm_r, p.moon_radius_m) > 0.5
    in_range = (rng >= p.range_min_m) & (rng <= p.range_max_m) & (jnp.abs(rng_rate) <= p.range_rate_max_mps)
    link = clear & in_range & (p.transponder_on > 0.5) & (p.failed < 0.5)
    return rng, rng_rate, rho_b, pointing_angles(rho_b), clear, link


def antenna_drive(params: RrParams, state: RrState, lem_r, lem_v, body_from_m, csm_r, csm_v,
                  antenna_command: RrCommand, dt) -> RrState:
    """(RR-3, RR-4) move the antenna for ``dt`` — tracking the CSM while it is in the beam at the
    start of the step, else toward the designate, each axis at most slew rate × dt — and run the
    lock timer on the signal after the move. Called every frame, this is the antenna's own
    tracking loop: it holds the CSM in the beam through body turns up to the slew rate, as long
    as the LOS moves less than half the beam width in one call (tested)."""
    p = params
    dt = jnp.asarray(dt, jnp.float64)
    _, _, rho_b, aim, _, link = _link(p, lem_r, lem_v, body_from_m, csm_r, csm_v)
    half_beam = 0.5 * p.beam_width_rad
    off_now = _angle_between(boresight_body(state.shaft_rad, state.trunnion_rad), rho_b)
    signal_now = link & (off_now <= half_beam)
    cmd = antenna_command
    track = (cmd.auto_track > 0.5) & signal_now
    s_target = jnp.where(track, aim[0], cmd.shaft_rad)
    t_target = jnp.where(track, aim[1], cmd.trunnion_rad)
    rate = jnp.where(cmd.slew_high > 0.5, p.slew_rates_radps[1], p.slew_rates_radps[0])
    shaft = wrap_to_pi(_step_toward(state.shaft_rad, s_target, rate * dt, True))
    trunnion = jnp.clip(_step_toward(state.trunnion_rad, t_target, rate * dt, False),
                        p.trunnion_limits_rad[0], p.trunnion_limits_rad[1])
    signal = link & (_angle_between(boresight_body(shaft, trunnion), rho_b) <= half_beam)
    timer = jnp.where(signal, state.lock_timer_s + dt, 0.0)
    return RrState(shaft_rad=shaft, trunnion_rad=trunnion, lock_timer_s=timer)


def radar_reading(params: RrParams, state: RrState, key, frame, lem_r, lem_v, body_from_m, csm_r,
                  csm_v) -> RrReading:
    """(RR-3, RR-5, RR-6) one reading with the antenna where ``state`` has it: data good once the
    signal has lasted the lock time; noise drawn from ``key`` folded with ``frame``."""
    p = params
    k = jax.random.fold_in(_wrap_key(key), jnp.asarray(frame, jnp.uint32))
    k_r, k_rr, k_s, k_t = jax.random.split(k, 4)
    rng, rng_rate, rho_b, aim, clear, link = _link(p, lem_r, lem_v, body_from_m, csm_r, csm_v)
    shaft, trunnion = state.shaft_rad, state.trunnion_rad
    off = _angle_between(boresight_body(shaft, trunnion), rho_b)
    in_beam = off <= 0.5 * p.beam_width_rad
    signal = link & in_beam
    good = signal & (state.lock_timer_s >= p.lock_time_s - 1e-9)

    # measurements (RR-5) and the LGC's counts (RR-6)
    sigma_r = p.range_noise_m + p.range_noise_fraction * rng
    r_m = rng * (1.0 + p.range_scale_error) + p.range_bias_m + sigma_r * jax.random.normal(k_r, ())
    rr_m = (rng_rate * (1.0 + p.range_rate_scale_error) + p.range_rate_bias_mps
            + p.range_rate_noise_mps * jax.random.normal(k_rr, ()))
    s_m = shaft + p.shaft_bias_rad + p.angle_noise_rad * jax.random.normal(k_s, ())
    t_m = trunnion + p.trunnion_bias_rad + p.angle_noise_rad * jax.random.normal(k_t, ())
    r_counts = quantise_round(r_m / p.range_lsb_m)
    rr_counts = quantise_round(rr_m / p.range_rate_lsb_mps)
    s_counts = angle_to_counts(s_m)
    t_counts = angle_to_counts(t_m)
    q = p.quantize > 0.5
    r_out = _quantize(r_m, p.range_lsb_m, p.quantize)
    rr_out = _quantize(rr_m, p.range_rate_lsb_mps, p.quantize)
    s_out = wrap_to_pi(jnp.where(q, counts_to_angle(s_counts), s_m))
    t_out = wrap_to_pi(jnp.where(q, counts_to_angle(t_counts), t_m))

    z = lambda x: jnp.where(good, x, 0.0)
    return RrReading(
        range_m=z(r_out), range_rate_mps=z(rr_out), shaft_rad=z(s_out), trunnion_rad=z(t_out),
        range_counts=z(r_counts), range_rate_counts=z(rr_counts), shaft_counts=z(s_counts),
        trunnion_counts=z(t_counts), data_good=good.astype(jnp.float64), signal=signal.astype(jnp.float64),
        in_beam=in_beam.astype(jnp.float64), los_clear=clear.astype(jnp.float64),
        true_range_m=rng, true_range_rate_mps=rng_rate, true_shaft_rad=aim[0], true_trunnion_rad=aim[1],
        off_boresight_rad=off, los_body=rho_b / jnp.maximum(rng, 1e-9))


def rendezvous_radar_update(params: RrParams, state: RrState, key, frame, lem_r, lem_v, body_from_m,
                            csm_r, csm_v, antenna_command: RrCommand, dt):
    """Advance the antenna by ``dt`` (:func:`antenna_drive`) and take one reading
    (:func:`radar_reading`) (RR-1 … RR-6).

    ``lem_r``, ``lem_v``, ``csm_r``, ``csm_v``: true states in M axes (inertial); ``body_from_m``
    the LEM's true attitude; ``key`` a PRNG key or key data (uint32[2]) folded with ``frame``
    (the frame index, so each frame draws fresh noise). Returns ``(RrState, RrReading)``.
    """
    st = antenna_drive(params, state, lem_r, lem_v, body_from_m, csm_r, csm_v, antenna_command, dt)
    return st, radar_reading(params, st, key, frame, lem_r, lem_v, body_from_m, csm_r, csm_v)


#: Telemetry channel specs (name, unit, frame, description) for :func:`rr_channels`.
RR_CHANNELS = (
    ("rr.range_m", "m", "-", "RR range as the LGC reads it (9.38 ft counts; 0 if not data good) (RR-5, RR-6)."),
    ("rr.range_rate_mps", "m/s", "-", "RR range rate as the LGC reads it (−0.6278 ft/s counts) (RR-5, RR-6)."),
    ("rr.shaft_deg", "deg", "B", "RR shaft CDU angle S (RR-1)."),
    ("rr.trunnion_deg", "deg", "B", "RR trunnion CDU angle T (RR-1)."),
    ("rr.data_good", "1", "-", "RR data good: signal held for the lock time (RR-3)."),
    ("rr.signal", "1", "-", "CSM in the beam, in range, LOS clear of the Moon, transponder on (RR-3)."),
    ("rr.true_range_m", "m", "-", "True LEM→CSM range."),
    ("rr.off_boresight_deg", "deg", "B", "Angle between the RR boresight and the CSM."),
)


def rr_channels(r: RrReading) -> dict:
    """Telemetry channels of one reading (``rr.*``)."""
    deg = 1.0 / DEG
    return {"rr.range_m": r.range_m, "rr.range_rate_mps": r.range_rate_mps, "rr.shaft_deg": r.shaft_rad * deg,
            "rr.trunnion_deg": r.trunnion_rad * deg, "rr.data_good": r.data_good, "rr.signal": r.signal,
            "rr.true_range_m": r.true_range_m, "rr.off_boresight_deg": r.off_boresight_rad * deg}
