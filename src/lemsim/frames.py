"""Frames and rotations: the one place that builds direction-cosine matrices.

Conventions (used everywhere in lemsim, as the seed writes them):

* A matrix ``g`` maps vector *components*: ``r_B = g @ r_M`` (the seed's D-40). Such a matrix is
  named ``<to>_from_<from>`` in code (``body_from_m``) and is orthonormal, det +1.
* ``rot_x(a)``, ``rot_y(a)``, ``rot_z(a)`` are the elementary *frame* rotations: the components of
  a fixed vector in a frame turned by ``+a`` (right hand) about that axis.
* A quaternion is scalar-first ``q = (w, x, y, z)`` (Hamilton product). The attitude quaternion
  of a body relative to a frame F gives ``body_from_f = quat_to_dcm(q)``; its kinematics with
  the body rate ω_B in body axes is ``q̇ = ½ q ⊗ (0, ω_B)`` (``quat_derivative``).

The seed's frames: M (Moon-centred inertial, mean equator and equinox of date), S
(selenographic), B (LEM body: +X thrust axis, +Z forward, +Y right), P (actual stable member),
R (desired platform, REFSMMAT), T_q (telescope detent q), W_q (windows), and the table axes of
the rendezvous simulator. Euler sequences (``euler_to_dcm``/``dcm_to_euler``) and the seed's
named sequences (sheet L gimbals, D-40 body attitude, sheet J drives) follow below;
docs/frames.md lists them with their seed ids.
"""

from __future__ import annotations

import jax.numpy as jnp


def rot_x(a):
    """Frame rotation by ``a`` (rad) about X: components in the turned frame."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([o, z, z], -1), jnp.stack([z, c, s], -1), jnp.stack([z, -s, c], -1)], -2)


def rot_y(a):
    """Frame rotation by ``a`` (rad) about Y: components in the turned frame."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([c, z, -s], -1), jnp.stack([z, o, z], -1), jnp.stack([s, z, c], -1)], -2)


def rot_z(a):
    """Frame rotation by ``a`` (rad) about Z: components in the turned frame."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([c, s, z], -1), jnp.stack([-s, c, z], -1), jnp.stack([z, z, o], -1)], -2)


def skew(v):
    """The cross-product matrix: ``skew(a) @ b == cross(a, b)``."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack([jnp.stack([o, -z, y], -1), jnp.stack([z, o, -x], -1), jnp.stack([-y, x, o], -1)], -2)


# --- quaternions -------------------------------------------------------------------------------

def quat_multiply(p, q):
    """Hamilton product ``p ⊗ q`` of scalar-first quaternions."""
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack([
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ], -1)


def quat_normalize(q):
    """``q / |q|``."""
    n2 = q[..., 0] * q[..., 0] + q[..., 1] * q[..., 1] + q[..., 2] * q[..., 2] + q[..., 3] * q[..., 3]
    return q / jnp.sqrt(n2)[..., None]


def quat_derivative(q, omega_body):
    """Attitude kinematics ``q̇ = ½ q ⊗ (0, ω_B)`` (ω_B: body rate in body axes, rad/s)."""
    w = jnp.concatenate([jnp.zeros_like(omega_body[..., :1]), omega_body], -1)
    return 0.5 * quat_multiply(q, w)


def quat_to_dcm(q):
    """Attitude quaternion → ``body_from_f`` direction-cosine matrix (``r_B = g r_F``) of q/|q|
    (the RK4 stages' quaternions are not unit): the products scaled by 2/|q|², one division and no
    square root."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    k = 2.0 / (ww + xx + yy + zz)          # the rotation of q/|q|, without the square root
    # active rotation R (f_from_body); the component map is its transpose
    r = jnp.stack([
        jnp.stack([1 - k * (yy + zz), k * (x * y - w * z), k * (x * z + w * y)], -1),
        jnp.stack([k * (x * y + w * z), 1 - k * (xx + zz), k * (y * z - w * x)], -1),
        jnp.stack([k * (x * z - w * y), k * (y * z + w * x), 1 - k * (xx + yy)], -1),
    ], -2)
    return jnp.swapaxes(r, -1, -2)


def dcm_to_quat(g):
    """``body_from_f`` matrix → attitude quaternion with w ≥ 0 (Shepperd's method, branch-free)."""
    r = jnp.swapaxes(g, -1, -2)  # active rotation f_from_body
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    tr = m00 + m11 + m22
    cand = jnp.stack([
        jnp.stack([1 + tr, r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1),
        jnp.stack([r[..., 2, 1] - r[..., 1, 2], 1 + 2 * m00 - tr, r[..., 0, 1] + r[..., 1, 0], r[..., 0, 2] + r[..., 2, 0]], -1),
        jnp.stack([r[..., 0, 2] - r[..., 2, 0], r[..., 0, 1] + r[..., 1, 0], 1 + 2 * m11 - tr, r[..., 1, 2] + r[..., 2, 1]], -1),
        jnp.stack([r[..., 1, 0] - r[..., 0, 1], r[..., 0, 2] + r[..., 2, 0], r[..., 1, 2] + r[..., 2, 1], 1 + 2 * m22 - tr], -1),
    ], -2)
    diag = jnp.stack([1 + tr, 1 + 2 * m00 - tr, 1 + 2 * m11 - tr, 1 + 2 * m22 - tr], -1)
    k = jnp.argmax(diag, axis=-1)
    q = jnp.take_along_axis(cand, k[..., None, None], axis=-2)[..., 0, :]
    q = quat_normalize(q)
    return q * jnp.where(q[..., :1] < 0, -1.0, 1.0)


# --- general Euler sequences -------------------------------------------------------------------
#
# A sequence is a 3-letter string of axis names read in the order the rotations are made, e.g.
# "YZX": first about Y through a1, then about the new Z through a2, then about the newest X
# through a3. With frame rotations the matrix is the product in reverse order,
#     euler_to_dcm((a1, a2, a3), "YZX") == rot_x(a3) @ rot_z(a2) @ rot_y(a1),
# and it maps components from the starting frame to the final one (``final_from_start``).
# Quadrant conventions of ``dcm_to_euler`` (Tait–Bryan sequences, three distinct axes):
# middle angle a2 in [-π/2, π/2], outer angles a1, a3 in (-π, π]. At the middle-angle
# singularity (|a2| = π/2, "gimbal lock") only a1 ± a3 is defined: a3 is set to 0 there.
# Use ``wrap_to_2pi`` where an angle is shown in [0, 2π) (CDU counters, right ascension).

_AXES = {"X": 0, "Y": 1, "Z": 2}
_ROT = (rot_x, rot_y, rot_z)
_GIMBAL_LOCK_COS = 1e-10


def _parse_sequence(sequence: str) -> tuple[int, int, int]:
    seq = sequence.upper()
    if len(seq) != 3 or any(c not in _AXES for c in seq):
        raise ValueError(f"sequence must be three of X, Y, Z (e.g. 'YZX'), got {sequence!r}")
    i, j, k = (_AXES[c] for c in seq)
    if i == j or j == k:
        raise ValueError(f"sequence {sequence!r}: consecutive axes must differ")
    return i, j, k


def _split_angles(angles):
    a = jnp.asarray(angles)
    return a[..., 0], a[..., 1], a[..., 2]


def euler_to_dcm(angles, sequence: str):
    """Direction-cosine matrix of an Euler sequence (frame rotations, ``final_from_start``).

    ``angles`` has a last axis of 3 (a1, a2, a3) in rad; ``sequence`` is static (e.g. "YZX").
    ``euler_to_dcm((a1, a2, a3), "YZX") == rot_x(a3) @ rot_z(a2) @ rot_y(a1)``. Any valid
    sequence is accepted here, Tait–Bryan ("YZX") or proper Euler ("ZXZ").
    """
    i, j, k = _parse_sequence(sequence)
    a1, a2, a3 = _split_angles(angles)
    return _ROT[k](a3) @ _ROT[j](a2) @ _ROT[i](a1)


def dcm_to_euler(m, sequence: str):
    """Inverse of :func:`euler_to_dcm` for the Tait–Bryan sequences (three distinct axes).

    Returns ``(..., 3)`` angles: a2 in [-π/2, π/2], a1 and a3 in (-π, π]. With ``e`` the sign
    of the permutation (i, j, k) of the sequence's axes (+1 for XYZ, YZX, ZXY):
    ``m[k, i] = e sin a2``, ``a1 = atan2(-e m[k, j], m[k, k])``, ``a3 = atan2(-e m[j, i], m[i, i])``.
    At gimbal lock (cos a2 ≈ 0) a3 is set to 0 and a1 is read from ``R_j(a2)ᵀ m = R_i(a1)``.
    Branch-free (``jnp.where``), so it runs under jit and vmap.
    """
    i, j, k = _parse_sequence(sequence)
    if i == k:
        raise ValueError(f"dcm_to_euler handles Tait-Bryan sequences only, got {sequence!r}")
    e = 1.0 if (j - i) % 3 == 1 else -1.0
    m = jnp.asarray(m)
    s2 = e * m[..., k, i]
    c2 = jnp.sqrt(m[..., k, k] ** 2 + m[..., k, j] ** 2)
    a2 = jnp.arctan2(s2, c2)
    a1 = jnp.arctan2(-e * m[..., k, j], m[..., k, k])
    a3 = jnp.arctan2(-e * m[..., j, i], m[..., i, i])
    # gimbal lock: a3 := 0, then R_i(a1) = R_j(a2)^T m; for a frame rotation about axis i,
    # R[i+1, i+2] = sin a and R[i+1, i+1] = cos a (indices mod 3).
    r1 = jnp.swapaxes(_ROT[j](a2), -1, -2) @ m
    p, q = (i + 1) % 3, (i + 2) % 3
    a1_lock = jnp.arctan2(r1[..., p, q], r1[..., p, p])
    lock = c2 < _GIMBAL_LOCK_COS
    a1 = jnp.where(lock, a1_lock, a1)
    a3 = jnp.where(lock, 0.0, a3)
    return jnp.stack([a1, a2, a3], -1)


def euler_rates(angles, omega, sequence: str):
    """Euler-angle rates (ȧ1, ȧ2, ȧ3) from the angular velocity ω in the final frame's axes.

    The final frame turns relative to the start frame with ω = R_k(a3) R_j(a2) e_i ȧ1 +
    R_k(a3) e_j ȧ2 + e_k ȧ3 (components in the final frame); this solves that 3×3 system.
    For "YZX" it is the seed's (L-13): θ̇ = (ω_y cos φ − ω_z sin φ)/cos ψ,
    ψ̇ = ω_z cos φ + ω_y sin φ, φ̇ = ω_x − tan ψ (ω_y cos φ − ω_z sin φ). Singular at
    cos a2 = 0 (Tait–Bryan) as the seed notes for the middle gimbal.
    """
    i, j, k = _parse_sequence(sequence)
    a1, a2, a3 = _split_angles(angles)
    eye = jnp.eye(3)
    rk = _ROT[k](a3)
    c1 = rk @ _ROT[j](a2) @ eye[i]
    c2 = rk @ eye[j]
    c3 = jnp.broadcast_to(eye[k], c1.shape)
    b = jnp.stack([c1, c2, c3], -1)
    return jnp.linalg.solve(b, jnp.asarray(omega)[..., None])[..., 0]


def wrap_to_pi(a):
    """Angle to (-π, π]."""
    return jnp.pi - jnp.mod(jnp.pi - a, 2.0 * jnp.pi)


def wrap_to_2pi(a):
    """Angle to [0, 2π) (CDU counters, right ascension as the seed lists it, 0–360°)."""
    return jnp.mod(a, 2.0 * jnp.pi)


# --- the seed's named sequences: IMU platform and gimbals (sheet L) -----------------------------

def platform_dcm(theta, psi, phi):
    """Platform orientation N_ij, (l-11): ``r_P = N r_M`` (``platform_from_m``).

    Seed documentation (sheet L, §A.1.a): θ about Y_n, then ψ about the new Z, then φ about the
    new X — sequence "YZX": ``rot_x(φ) @ rot_z(ψ) @ rot_y(θ)``. The same sequence builds the
    drift matrix Q_ij of (L-11) from the drift angles θ_d, ψ_d, φ_d (whose first row reads
    [cos ψ cos θ, sin ψ, −cos ψ sin θ] in the seed), and the reference frames of (L-14).
    """
    return euler_to_dcm(jnp.stack(jnp.broadcast_arrays(theta, psi, phi), -1), "YZX")


def platform_angles(n):
    """(θ, ψ, φ) of :func:`platform_dcm` (ψ in [-π/2, π/2], θ, φ in (-π, π])."""
    return dcm_to_euler(n, "YZX")


def gimbal_dcm(theta_imu, psi_imu, phi_imu):
    """Body from stable member through the IMU gimbals, the d'_ij of (L-17): ``r_B = d' r_P``.

    Apollo gimbal order: inner (pitch, about the stable-member Y) θ_IMU, middle (yaw, Z) ψ_IMU,
    outer (roll, body X) φ_IMU — sequence "YZX": ``rot_x(φ) @ rot_z(ψ) @ rot_y(θ)``.
    Caged, d' = I and all three angles are zero (seed §A.1.b).
    """
    return euler_to_dcm(jnp.stack(jnp.broadcast_arrays(theta_imu, psi_imu, phi_imu), -1), "YZX")


def gimbal_angles(d):
    """IMU gimbal angles (θ_IMU, ψ_IMU, φ_IMU) from d'_ij — the resolver readouts of (L-10).

    Inner/pitch θ and outer/roll φ in (-π, π], middle/yaw ψ in [-π/2, π/2]; wrap with
    ``wrap_to_2pi`` for CDU counts. The seed gives no gimbal-lock logic (the crew cage the
    platform when |ψ_IMU| nears 70°); at |ψ| = 90° φ is returned as 0.
    """
    return dcm_to_euler(d, "YZX")


def body_dcm(pitch, yaw, roll):
    """LEM body attitude g_ij of (D-40), ``r_B = g r_M`` (``body_from_m``), from FDAI-order angles.

    Sheet D is not in the excerpt; this stands in for it with the order the LM FDAI shows and the
    IMU gimbals use: pitch about Y, then yaw about the new Z, then roll about the new X
    ("YZX": ``rot_x(roll) @ rot_z(yaw) @ rot_y(pitch)``). With the platform aligned to M these
    angles equal the IMU gimbal angles.
    """
    return euler_to_dcm(jnp.stack(jnp.broadcast_arrays(pitch, yaw, roll), -1), "YZX")


def body_angles(g):
    """(pitch, yaw, roll) of :func:`body_dcm` (yaw in [-π/2, π/2])."""
    return dcm_to_euler(g, "YZX")


# --- sheet J: visual display drives ------------------------------------------------------------

_HALF_PI = 0.5 * jnp.pi


def film_strip_dcm(node, incl):
    """Film-strip axes from central-body axes Q = S or G, (1-24)/(j-4): ``r_f = M(Ω_f, i_f) r_Q``.

    Ω_f about Z, then i_f about the new X: ``rot_x(i_f) @ rot_z(Ω_f)`` (the seed's matrix).
    """
    return rot_x(incl) @ rot_z(node)


def geographic_from_inertial_dcm(gha):
    """(J-49): geographic axes from E-frame axes, ``rot_z(GHA)``."""
    return rot_z(gha)


def terrain_from_film_dcm(theta_f, delta_f):
    """Terrain axes T from film-strip axes, (j-8): ``r_T = M(θ_f, δ_f) r_f``.

    θ_f about Z_f, then δ_f about the new Y taken negative (X_T along the local radius):
    ``rot_y(-δ_f) @ rot_z(θ_f)``, which reproduces the seed's matrix
    [[cos θ cos δ, cos δ sin θ, sin δ], [−sin θ, cos θ, 0], [−sin δ cos θ, −sin δ sin θ, cos δ]].
    """
    return rot_y(-delta_f) @ rot_z(theta_f)


def mep_optics_dcm(psi, sigma, phi):
    """MEP / L&A optical-head axes from local terrain axes, (j-6): ``r_pq = M(ψ*, σ*, φ*) r_T``.

    Reconstructed from the seed's words (the OCR'd matrix is garbled; its first column
    [cos φ sin σ, −sin φ sin σ, −cos σ] and the zero-angle relation agree with this):
    at zero drive angles x_pq = z_T, y_pq = y_T, z_pq = −x_T (line of sight to nadir, i.e.
    ``rot_y(-π/2)``); then azimuth ψ* about −x_T, elevation σ* about the new y, and roll φ*
    about the line of sight z_pq. So ``M = rot_z(φ) @ rot_y(σ − π/2) @ rot_x(−ψ)``, an "XYZ"
    sequence with angles (−ψ, σ − π/2, φ). Line of sight: z_pq = (−cos σ, sin σ sin ψ,
    sin σ cos ψ) in T; σ = π/2 looks along the local horizon.
    """
    return rot_z(phi) @ rot_y(sigma - _HALF_PI) @ rot_x(-psi)


def mep_drive_angles(n):
    """Drive angles (ψ*, σ*, φ*) from N_gk = M(ψ*, σ*, φ*) of (J-46) — stands in for (J-41).

    σ* in [0, π] (0: nadir, π/2: horizon), ψ*, φ* in (-π, π]. The mathematical singularity of
    this sequence is the line of sight along the local vertical (σ* = 0 or π), where φ* := 0.
    The seed's J-42 note (lock "at σ* = π/2") is reconciled in ``displays.visual.mep_drives``.
    """
    a = dcm_to_euler(n, "XYZ")
    return jnp.stack([wrap_to_pi(-a[..., 0]), a[..., 1] + _HALF_PI, a[..., 2]], -1)


def post_trunnion_dcm(phi_ls, theta_ls):
    """Rendezvous-simulator optical head: LEM body from table axes, q_ij of (J-63).

    Rotation φ_LS about the post ρ₁, then θ_LS about the new trunnion axis:
    ``rot_y(θ_LS) @ rot_x(φ_LS)`` = [[cos θ, sin θ sin φ, −sin θ cos φ], [0, cos φ, sin φ],
    [sin θ, −cos θ sin φ, cos θ cos φ]] (the seed's matrix).
    """
    return rot_y(theta_ls) @ rot_x(phi_ls)


def los_azimuth_elevation(rho):
    """Line-of-sight azimuth A and elevation E of ``rho`` in the axes it is given in.

    The one function for these angles (docs/rendezvous_derivation.md): the seed's measurement
    estimates Â, Ê of the midcourse sheet (MC-2, platform axes: Â = atan(Y/√(X²+Z²)),
    Ê = atan(−X/Z)), the rendezvous radar's shaft and trunnion (S = −E, T = −A of the LOS in
    navigation-base axes, ``sensors.rendezvous_radar``) and the visual drives' post and
    trunnion angles (J-64 with j-10: φ_LS = A, θ_LS = E; see :func:`post_trunnion_angles`).

    A = atan2(y, √(x² + z²)) ∈ [−π/2, π/2], E = atan2(−x, z) ∈ (−π, π]: a vector along +z has
    A = E = 0; ``post_trunnion_dcm(A, E) @ (0, 0, |ρ|) = ρ``. Returns a ``(..., 2)`` array (A, E).
    The root is floored so the derivatives stay finite on the ±y axis (where E is undefined).
    """
    x, y, z = rho[..., 0], rho[..., 1], rho[..., 2]
    q = jnp.sqrt(jnp.maximum(x * x + z * z, 1e-300))
    return jnp.stack([jnp.arctan2(y, q), jnp.arctan2(-x, z)], -1)


def post_trunnion_angles(rho_b):
    """Post and trunnion drive angles (φ_LS, θ_LS) that put ρ'_B along ρ₃, (J-64) with (j-10).

    The seed's J-64: tan θ_LS = −ρ'_x / ρ'_z, tan φ_LS = ρ'_y / (ρ'_z cos θ_LS − ρ'_x sin θ_LS).
    With θ_LS = atan2(−ρ'_x, ρ'_z) the denominator is ρ'_z cos θ − ρ'_x sin θ = √(ρ'_x² + ρ'_z²),
    so (φ_LS, θ_LS) are exactly the LOS azimuth and elevation (A, E) of
    :func:`los_azimuth_elevation`, which this calls (one function for the radar, the LGC's
    estimates and the visual drives). θ_LS in (−π, π], φ_LS in [−π/2, π/2]. The same form gives
    the telescope / overhead-window drives (J-71a) from ρ_B_Tq. Returns ``(..., 2)`` (φ_LS, θ_LS).
    """
    return los_azimuth_elevation(rho_b)


def window_raster_dcm(theta, phi, psi):
    """Fictitious body axes from telescope axes, h'_ij of (J-72): ``ρ_B_Tq = h' r_Tq``.

    θ' about y_Tq, then φ' about the new x, then the raster rotation ψ' about the new z
    (sequence "YXZ": ``rot_z(ψ') @ rot_x(φ') @ rot_y(θ')``); the angles come from (J-74):
    φ' = −φ_wr + φ_Tq, θ' = −θ_wr + θ_Tq, ψ' = ψ_ras.
    """
    return euler_to_dcm(jnp.stack(jnp.broadcast_arrays(theta, phi, psi), -1), "YXZ")



def csm_docking_gimbal_dcm(psi_g, theta_g, phi_g):
    """CSM docking-model body axes from table axes, (J-11): ``r_B/C = G r_table``.

    At zero gimbal angles x_B/C = ρ₃, y_B/C = ρ₂, z_B/C = −ρ₁ (``rot_y(-π/2)``); then the
    outer gimbal ψ_G about −ρ₁ (= z_B/C), the middle θ_G about the new y, the inner φ_G about
    the new x: ``rot_x(φ) @ rot_y(θ) @ rot_z(ψ) @ rot_y(-π/2)``. Its first column
    [sin θ, −sin φ cos θ, −cos φ cos θ] matches the legible entries of the seed's matrix.
    """
    zyx = euler_to_dcm(jnp.stack(jnp.broadcast_arrays(psi_g, theta_g, phi_g), -1), "ZYX")
    return zyx @ rot_y(-_HALF_PI)


def csm_docking_gimbal_angles(p):
    """(ψ_G, θ_G, φ_G) of the CSM docking model from P_ij of (J-61) — the seed's (J-60).

    θ_G (middle) in [-π/2, π/2], ψ_G, φ_G in (-π, π].
    """
    return dcm_to_euler(p @ rot_y(_HALF_PI), "ZYX")


def csm_attitude_dcm(psi_c, theta_c, phi_c):
    """CSM body from inertial axes, (g_ij)_c of (J-62): ψ_c about Z_n, θ_c about Y', φ_c about X'.

    Sequence "ZYX": ``rot_x(φ_c) @ rot_y(θ_c) @ rot_z(ψ_c)`` (seed reference 38).
    """
    return euler_to_dcm(jnp.stack(jnp.broadcast_arrays(psi_c, theta_c, phi_c), -1), "ZYX")


def csm_attitude_angles(g_c):
    """(ψ_c, θ_c, φ_c) of :func:`csm_attitude_dcm`."""
    return dcm_to_euler(g_c, "ZYX")


# --- vectors ----------------------------------------------------------------------------------

def unit(v, eps=1e-300):
    """``v / |v|`` along the last axis (a zero vector stays zero, so traced code stays finite)."""
    v = jnp.asarray(v)
    n = jnp.linalg.norm(v, axis=-1, keepdims=True)
    return v / jnp.maximum(n, eps)


def angle_between(a, b):
    """Angle (rad, [0, π]) between two vectors, ``atan2(|a × b|, a · b)`` (good at 0 and π)."""
    return jnp.arctan2(jnp.linalg.norm(jnp.cross(a, b), axis=-1), jnp.sum(a * b, -1))


def lvlh_from_m(r, v):
    """Local vertical / local horizontal: X up, Z along the horizontal velocity, Y = Z × X."""
    x = r / jnp.linalg.norm(r)
    h = v - jnp.dot(v, x) * x
    z = h / jnp.linalg.norm(h)
    y = jnp.cross(z, x)
    return jnp.stack([x, y, z])
