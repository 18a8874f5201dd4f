"""The LM landing radar (LR): altimeter beam and three Doppler velocity beams.

The seed refers to the landing radar and its lunar-landmass model (G-40/G-46) but the excerpt
does not include those sheets, so this model is built from the physics and the public figures of
../shared/REFERENCES.md ([LGC] Luminary 099). Equation ids ``LR-n`` are this project's labels
(docs/equations.md).

Antenna axes A and the two antenna positions (LR-1)
---------------------------------------------------
The antenna is mounted on the descent stage and tilts about the body Y axis: position 1
(descent, "tilted 24°") and position 2 (hover, 0°) [LGC, REFERENCES.md]. The LGC turns
antenna vectors into navigation-base (body) axes with the Euler rotations LRBETA about Y, then
LRALPHA about X, through its SMNB routine (the CDU order Y, Z, X of the IMU gimbals), so with
the frame rotations of :mod:`lemsim.frames`

    body_from_antenna = rot_x(α) rot_y(β),   β = β₁ = 24° (position 1) or β₂ = 0° (position 2).  (LR-1)

α (a small mounting yaw about X; the flown pad load is ≈ 6°, a secondary figure not in
REFERENCES.md) defaults to 0. A position between 1 and 2 (the antenna slewing) interpolates β
linearly and makes all data not good.

Beams (LR-2)
------------
* Altimeter (range) beam: the LGC's HBEAMANT = (−0.4687018041, 0, −0.1741224271) (scaled by ½)
  [LGC CONTROLLED_CONSTANTS], i.e. the unit vector b_h = (−cos 20.38°, 0, −sin 20.38°): 20.38°
  from the antenna −X axis toward −Z (REFERENCES.md: "altimeter beam 20.38° from the antenna X
  axis"). In the braking attitude (face up, body −Z toward the surface) position 1 puts it
  44.4° from body −X, close to the local vertical.
* Velocity (Doppler) beams — reconstruction. The LGC reads the velocity as three components VX,
  VY, VZ along the antenna axes with scale factors −0.644, +1.212, +0.8668 ft/s per bit [LGC].
  A three-beam "lambda" pattern (three corners of a Janus square) d₁ = (−c, q_y, q_z),
  d₂ = (−c, −q_y, q_z), d₃ = (−c, −q_y, −q_z) with Doppler velocities u_i = d_i · v gives

      v_x = −(u₁ + u₃)/(2c),   v_y = (u₁ − u₂)/(2 q_y),   v_z = (u₂ − u₃)/(2 q_z),

  so if every Doppler channel has the same resolution δu per bit the component scale factors
  are −δu/(2c), δu/(2q_y), δu/(2q_z): the signs of the flown scale factors (VX negative, VY and
  VZ positive) come out of this pattern, and their ratios fix the geometry,
  c/q_y = 1.212/0.644, c/q_z = 0.8668/0.644, c² + q_y² + q_z² = 1:
  each beam 42.41° from the antenna −X axis (c = 0.73834). The beam matrix is an array leaf, so
  another geometry is a field replacement.

Range to the terrain (LR-3)
---------------------------
Each beam is a ray x(s) = p + s d (S axes, from the antenna position p). The terrain surface is
F(x) = |x| − R_terrain(lat, lon) = 0 (:mod:`lemsim.world.terrain`). The first crossing lies
between the entry into the sphere of the highest grid height and the exit from the sphere of the
lowest (closed-form sphere intersections, LR-3a); a fixed-count ray march (``n_march`` samples,
LR-3b) finds the first sample below the surface, ``n_bisect`` bisection steps narrow that
bracket, and one Newton step with the slope dF/ds from ``jax.jvp`` (LR-3c) leaves the value at
the root and gives forward-mode derivatives the implicit-function form. For a spherical Moon the
bracket has zero width and the range is the closed-form sphere intersection. Beam incidence is
the angle between −d and the surface normal ∇F/|∇F| (``jax.grad``).

Doppler (LR-4)
--------------
The ground point is fixed in S, so the closing speed along a beam is d · (v − ω × p) exactly
(ω the Moon's rotation; the ω × (p − x) part is perpendicular to d). The three beam speeds get
noise, the electronics form the antenna-axis components by solving the 3×3 beam system, and
each component is quantised to its scale factor (LR-5). Range gets noise and is quantised to
1.079 ft per bit (LR-5). The antenna's own motion about the CG (body rate × offset) is added when
``omega_body_radps`` is given.

Altitude (LR-6): ``altitude_m`` = measured slant range × cos of the beam's angle from the local
vertical at the antenna (true geometry). The LGC forms its own version from its attitude and
position estimate (:func:`lemsim.lgc.navigation.lr_altitude_lgc`).

Data good (LR-7): altitude good when the radar is not failed, the antenna is at a position, the
altimeter beam hits the terrain at a slant range inside [range_min, range_max] with incidence
≤ the limit and no dropout; velocity good when every velocity beam hits with slant range ≤ the
velocity range limit, incidence ≤ the limit and |beam speed| ≤ its limit, and no dropout.
The channel failures ``altitude_failed`` / ``velocity_failed`` remove one channel each.
Dropouts are Bernoulli draws per call (probability ``dropout_probability`` for each of the
altitude and velocity channels). Outputs that are not good read 0. The limits are chosen values
(stated on the fields): the LR's own specification is not in REFERENCES.md.

Everything is jnp over pytrees with fixed iteration counts: jit-, vmap- and jacfwd-safe.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from lemsim.frames import rot_x, rot_y
from lemsim.numerics import dot3, matvec3, quantise_round, solve3
from lemsim.pytree import pytree_dataclass, static_field
from lemsim.units import DEG, FT
from lemsim.world.terrain import TerrainParams, altitude_above_terrain_m

Array = jnp.ndarray

#: HBEAMANT of Luminary 099 (CONTROLLED_CONSTANTS), the range beam in antenna axes (×½).
HBEAMANT = (-0.4687018041, 0.0, -0.1741224271)
#: LR scale factors [LGC]: altitude 1.079 ft/bit (low range); VX, VY, VZ ft/s per bit.
ALTITUDE_FT_PER_BIT = 1.079
VELOCITY_FTPS_PER_BIT = (-0.644, 1.212, 0.8668)


def _f(x) -> Array:
    return jnp.asarray(x, dtype=jnp.float64)


def altimeter_beam_antenna() -> np.ndarray:
    """Unit altimeter beam in antenna axes from HBEAMANT (20.38° from −X toward −Z)."""
    h = np.asarray(HBEAMANT, dtype=float)
    return h / np.linalg.norm(h)


def velocity_beams_antenna(scale_factors=VELOCITY_FTPS_PER_BIT) -> np.ndarray:
    """Rows d₁, d₂, d₃ of the reconstructed lambda beam pattern (module docstring, LR-2)."""
    sx, sy, sz = (abs(float(s)) for s in scale_factors)
    ry, rz = sx / sy, sx / sz                 # q_y / c and q_z / c
    c = 1.0 / math.sqrt(1.0 + ry * ry + rz * rz)
    qy, qz = ry * c, rz * c
    return np.array([[-c, qy, qz], [-c, -qy, qz], [-c, -qy, -qz]])


@pytree_dataclass
class LandingRadarParams:
    """Landing-radar geometry, scale factors, noise, data-good limits and switches (SI)."""

    antenna_beta_rad: Array
    """(2,) tilt about body Y at positions 1 and 2: 24°, 0° [LGC, REFERENCES.md]."""
    antenna_alpha_rad: Array
    """(2,) mounting rotation about X at positions 1 and 2 (flown pad load ≈ 6°; default 0)."""
    altimeter_beam_antenna: Array
    """(3,) unit range beam in antenna axes (HBEAMANT, 20.38° from −X)."""
    velocity_beams_antenna: Array
    """(3, 3) rows: unit Doppler beams in antenna axes (reconstructed lambda pattern)."""
    antenna_offset_body_m: Array
    """(3,) antenna position relative to the point ``position_m`` names (the CG), body axes."""
    altitude_lsb_m: Array
    """Range quantum: 1.079 ft per bit [LGC]."""
    velocity_lsb_mps: Array
    """(3,) VX, VY, VZ quanta: −0.644, 1.212, 0.8668 ft/s per bit [LGC]."""
    quantize: Array
    """1: quantise range and velocity to the scale factors; 0: continuous (analysis)."""
    range_noise_m: Array
    """1σ range noise floor (chosen 0.3 m)."""
    range_noise_fraction: Array
    """1σ range noise proportional to range (chosen 0.2 %)."""
    velocity_noise_mps: Array
    """1σ noise on each beam's Doppler speed (chosen 0.05 m/s)."""
    velocity_noise_fraction: Array
    """1σ Doppler noise proportional to the beam speed (chosen 0.2 %)."""
    range_min_m: Array
    """Altimeter data good from this slant range (chosen 0)."""
    range_max_m: Array
    """Altimeter data good up to this slant range (chosen 50,000 ft)."""
    velocity_range_max_m: Array
    """Velocity data good while every velocity beam's slant range is below this (chosen 40,000 ft)."""
    beam_speed_max_mps: Array
    """Velocity data good while every |beam speed| is below this (chosen 2,500 ft/s)."""
    incidence_max_rad: Array
    """Largest beam incidence on the surface for data good (chosen 70°)."""
    dropout_probability: Array
    """Probability per call that a channel (altitude, velocity) drops out (default 0)."""
    failed: Array
    """Failure switch: 1 = radar failed, no data good and all outputs 0."""
    altitude_failed: Array
    """1 = the altimeter (range) channel failed: altitude data never good, velocity unaffected."""
    velocity_failed: Array
    """1 = the velocity (Doppler) channel failed: velocity data never good, altitude unaffected."""
    antenna_stuck: Array
    """1 = the antenna drive failed: the antenna stays at position 1 whatever the LGC commands."""
    n_march: int = static_field(default=32)
    n_bisect: int = static_field(default=40)

    @classmethod
    def default(cls) -> "LandingRadarParams":
        return cls(
            antenna_beta_rad=_f([24.0 * DEG, 0.0]),
            antenna_alpha_rad=_f([0.0, 0.0]),
            altimeter_beam_antenna=_f(altimeter_beam_antenna()),
            velocity_beams_antenna=_f(velocity_beams_antenna()),
            antenna_offset_body_m=_f([0.0, 0.0, 0.0]),
            altitude_lsb_m=_f(ALTITUDE_FT_PER_BIT * FT),
            velocity_lsb_mps=_f([s * FT for s in VELOCITY_FTPS_PER_BIT]),
            quantize=_f(1.0),
            range_noise_m=_f(0.3),
            range_noise_fraction=_f(0.002),
            velocity_noise_mps=_f(0.05),
            velocity_noise_fraction=_f(0.002),
            range_min_m=_f(0.0),
            range_max_m=_f(50_000.0 * FT),
            velocity_range_max_m=_f(40_000.0 * FT),
            beam_speed_max_mps=_f(2_500.0 * FT),
            incidence_max_rad=_f(70.0 * DEG),
            dropout_probability=_f(0.0),
            failed=_f(0.0),
            altitude_failed=_f(0.0),
            velocity_failed=_f(0.0),
            antenna_stuck=_f(0.0),
        )


@pytree_dataclass
class LrMeasurement:
    """One landing-radar reading (zeros where the data are not good)."""

    slant_range_m: Array            # altimeter beam slant range (measured, quantised)
    altitude_m: Array               # slant range × cos(beam angle from the local vertical)
    velocity_antenna_mps: Array     # (3,) VX, VY, VZ: velocity relative to the surface, antenna axes
    altitude_good: Array            # 0/1
    velocity_good: Array            # 0/1
    velocity_beam_ranges_m: Array   # (3,) true slant ranges of the velocity beams (inf: no hit)
    true_slant_range_m: Array       # altimeter beam slant range, noise-free (inf: no hit)
    incidence_rad: Array            # (4,) altimeter, velocity 1..3
    beam_speeds_mps: Array          # (3,) true Doppler (closing) speeds
    body_from_antenna: Array        # (3, 3) at the present antenna position


# --- geometry ---------------------------------------------------------------------------------

def body_from_antenna(params: LandingRadarParams, antenna_position) -> Array:
    """``rot_x(α) rot_y(β)`` at antenna position 1 or 2 (LR-1); in between β, α interpolate."""
    w = jnp.clip(jnp.asarray(antenna_position, jnp.float64) - 1.0, 0.0, 1.0)
    beta = params.antenna_beta_rad[0] + w * (params.antenna_beta_rad[1] - params.antenna_beta_rad[0])
    alpha = params.antenna_alpha_rad[0] + w * (params.antenna_alpha_rad[1] - params.antenna_alpha_rad[0])
    return rot_x(alpha) @ rot_y(beta)


def sphere_entry(p, d, radius):
    """Ray/sphere intersection (LR-3a): (s_near, s_far, hit) for |p + s d| = radius, |d| = 1."""
    b = dot3(p, d)
    disc = b * b - (dot3(p, p) - radius * radius)
    ok = disc >= 0.0
    root = jnp.sqrt(jnp.where(ok, disc, 0.0))
    return -b - root, -b + root, ok


def _surface_f(terrain: TerrainParams, x):
    return altitude_above_terrain_m(terrain, x)


def ray_terrain_range(terrain: TerrainParams, p_s, d_s, n_march: int = 32, n_bisect: int = 40):
    """Slant range along the unit ray ``p_s + s d_s`` (S axes) to the first terrain crossing.

    LR-3: bracket between the spheres of the highest and lowest grid heights (a), a fixed-count
    march for the first sample at or below the surface (b), bisection and one Newton step (c).
    Returns ``(range_m, hit, incidence_rad)``; range is +inf where the ray misses.
    """
    r_ref = terrain.reference_radius_m
    h_hi = jnp.max(terrain.heights_m)
    h_lo = jnp.min(terrain.heights_m)
    s_top, _, hit_top = sphere_entry(p_s, d_s, r_ref + h_hi)
    s_bot, _, hit_bot = sphere_entry(p_s, d_s, r_ref + h_lo)
    closest = jnp.maximum(-dot3(p_s, d_s), 0.0)
    s_a = jnp.where(hit_top, jnp.maximum(s_top, 0.0), closest)
    s_b = jnp.where(hit_bot, s_bot, closest)
    s_a = jnp.maximum(s_a - 1.0, 0.0)
    s_b = jnp.maximum(s_b + 1.0, s_a)

    f = lambda s: _surface_f(terrain, p_s + s * d_s)
    ks = jnp.arange(n_march + 1, dtype=jnp.float64) / n_march
    ss = s_a + (s_b - s_a) * ks
    fs = jax.vmap(f)(ss)
    below = fs <= 0.0
    hit = jnp.any(below)
    idx = jnp.argmax(below)                       # first sample at or below the surface
    lo = jnp.where(idx > 0, ss[jnp.maximum(idx - 1, 0)], ss[0])
    hi = ss[idx]

    def bisect(_, bracket):
        a, b = bracket
        m = 0.5 * (a + b)
        under = f(m) <= 0.0
        return jnp.where(under, a, m), jnp.where(under, m, b)

    lo, hi = jax.lax.fori_loop(0, n_bisect, bisect, (lo, hi))
    s = 0.5 * (lo + hi)
    # one Newton step (LR-3c): value stays at the root, derivatives become implicit-function ones
    val, slope = jax.jvp(f, (s,), (jnp.ones_like(s),))
    slope_ok = jnp.abs(slope) > 1e-6
    s = s - jnp.where(slope_ok, val / jnp.where(slope_ok, slope, 1.0), 0.0)
    x = p_s + s * d_s
    grad = jax.grad(lambda y: _surface_f(terrain, y))(x)
    n = grad / jnp.sqrt(dot3(grad, grad))
    incidence = jnp.arccos(jnp.clip(-dot3(d_s, n), -1.0, 1.0))
    return jnp.where(hit, s, jnp.inf), hit, incidence


def _wrap_key(key):
    key = jnp.asarray(key)
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return key
    return jax.random.wrap_key_data(key)


def _quantize(x, lsb, on):
    return jnp.where(on > 0.5, quantise_round(x / lsb) * lsb, x)


def antenna_position_actual(params: LandingRadarParams, commanded):
    """Where the antenna is: the commanded position, or position 1 while ``antenna_stuck``."""
    return jnp.where(params.antenna_stuck > 0.5, 1.0, jnp.asarray(commanded, jnp.float64))


def landing_radar_measure(params: LandingRadarParams, key, position_m, velocity_mps, body_from_m,
                          s_from_m, omega_moon_m, terrain_params: TerrainParams, antenna_position,
                          omega_body_radps=None) -> LrMeasurement:
    """One landing-radar reading from the true state (LR-1 … LR-7).

    ``position_m``, ``velocity_mps``: the vehicle (CG) in M axes, inertial; ``body_from_m`` its
    true attitude; ``s_from_m`` the selenographic frame now; ``omega_moon_m`` the Moon's angular
    velocity in M axes; ``antenna_position`` 1 or 2 (array); ``key`` a PRNG key or key data
    (uint32[2]); ``omega_body_radps`` optional body rate for the antenna lever arm.
    """
    p = params
    k_range, k_vel, k_drop = jax.random.split(_wrap_key(key), 3)
    ba = body_from_antenna(p, antenna_position)
    m_from_body = jnp.swapaxes(body_from_m, -1, -2)
    m_from_antenna = m_from_body @ ba
    offset_m = matvec3(m_from_body, p.antenna_offset_body_m)
    p_m = position_m + offset_m
    v_m = velocity_mps
    if omega_body_radps is not None:
        v_m = v_m + matvec3(m_from_body, jnp.cross(omega_body_radps, p.antenna_offset_body_m))
    v_rel_m = v_m - jnp.cross(omega_moon_m, p_m)
    p_s = matvec3(s_from_m, p_m)

    beams_a = jnp.concatenate([p.altimeter_beam_antenna[None, :], p.velocity_beams_antenna], 0)  # (4, 3)
    beams_m = beams_a @ jnp.swapaxes(m_from_antenna, -1, -2)        # rows in M axes
    beams_s = beams_m @ jnp.swapaxes(s_from_m, -1, -2)
    ranges, hits, incid = jax.vmap(
        lambda d: ray_terrain_range(terrain_params, p_s, d, p.n_march, p.n_bisect))(beams_s)

    # altimeter
    true_range = ranges[0]
    finite_range = jnp.where(hits[0], true_range, 0.0)
    sigma_r = p.range_noise_m + p.range_noise_fraction * finite_range
    meas_range = _quantize(finite_range + sigma_r * jax.random.normal(k_range, ()), p.altitude_lsb_m, p.quantize)
    up = p_m / jnp.sqrt(dot3(p_m, p_m))
    cos_vert = -dot3(beams_m[0], up)
    altitude = meas_range * cos_vert

    # Doppler beams → antenna-axis components
    speeds = beams_m[1:] @ v_rel_m                                  # closing speeds d · v_rel
    sigma_v = p.velocity_noise_mps + p.velocity_noise_fraction * jnp.abs(speeds)
    meas_speeds = speeds + sigma_v * jax.random.normal(k_vel, (3,))
    v_ant = solve3(p.velocity_beams_antenna, meas_speeds)
    v_ant = _quantize(v_ant, p.velocity_lsb_mps, p.quantize)

    # data good (LR-7)
    pos = jnp.asarray(antenna_position, jnp.float64)
    at_position = (jnp.abs(pos - 1.0) < 1e-9) | (jnp.abs(pos - 2.0) < 1e-9)
    ok = (p.failed < 0.5) & at_position
    drops = jax.random.uniform(k_drop, (2,)) < p.dropout_probability
    alt_good = (ok & (p.altitude_failed < 0.5) & hits[0] & (finite_range >= p.range_min_m) & (finite_range <= p.range_max_m)
                & (incid[0] <= p.incidence_max_rad) & ~drops[0])
    vel_good = (ok & (p.velocity_failed < 0.5) & jnp.all(hits[1:]) & jnp.all(jnp.where(hits[1:], ranges[1:], jnp.inf) <= p.velocity_range_max_m)
                & jnp.all(incid[1:] <= p.incidence_max_rad) & jnp.all(jnp.abs(speeds) <= p.beam_speed_max_mps)
                & ~drops[1])
    return LrMeasurement(
        slant_range_m=jnp.where(alt_good, meas_range, 0.0),
        altitude_m=jnp.where(alt_good, altitude, 0.0),
        velocity_antenna_mps=jnp.where(vel_good, v_ant, 0.0),
        altitude_good=alt_good.astype(jnp.float64),
        velocity_good=vel_good.astype(jnp.float64),
        velocity_beam_ranges_m=ranges[1:],
        true_slant_range_m=true_range,
        incidence_rad=incid,
        beam_speeds_mps=speeds,
        body_from_antenna=ba,
    )


def lr_channels(m: LrMeasurement) -> dict:
    """Telemetry channels of one reading (``lr.*``)."""
    out = {
        "lr.slant_range_m": m.slant_range_m,
        "lr.altitude_m": m.altitude_m,
        "lr.altitude_good": m.altitude_good,
        "lr.velocity_good": m.velocity_good,
    }
    for i, a in enumerate("xyz"):
        out[f"lr.velocity_{a}_mps"] = m.velocity_antenna_mps[i]
    return out
