"""Euler sequences and the seed's named rotation builders (lemsim.frames).

Every reference matrix here is written out independently in NumPy (elementary frame rotations
or the seed's printed matrices), never built with the code under test.
"""

from __future__ import annotations

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
from elementary import rx, ry, rz
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import lemsim  # noqa: F401  (float64)
from lemsim import frames as F

SETTINGS = settings(max_examples=40, deadline=None)
ang = st.floats(min_value=-math.pi + 1e-3, max_value=math.pi - 1e-3)
mid = st.floats(min_value=-math.pi / 2 + 1e-3, max_value=math.pi / 2 - 1e-3)


# independent elementary frame rotations (components of a fixed vector in the turned frame)
R = {"X": rx, "Y": ry, "Z": rz}
TAIT_BRYAN = ["".join(p) for p in itertools.permutations("XYZ")]
PROPER = ["XYX", "XZX", "YXY", "YZY", "ZXZ", "ZYZ"]


def explicit(seq, a):
    return R[seq[2]](a[2]) @ R[seq[1]](a[1]) @ R[seq[0]](a[0])


def test_elementary_rotation_meaning():
    # a frame turned +90° about Z sees the old X axis along its -Y
    np.testing.assert_allclose(np.asarray(F.rot_z(math.pi / 2)) @ [1, 0, 0], [0, -1, 0], atol=1e-15)
    np.testing.assert_allclose(np.asarray(F.rot_x(math.pi / 2)) @ [0, 1, 0], [0, 0, -1], atol=1e-15)
    np.testing.assert_allclose(np.asarray(F.rot_y(math.pi / 2)) @ [0, 0, 1], [-1, 0, 0], atol=1e-15)


@SETTINGS
@given(st.sampled_from(TAIT_BRYAN + PROPER), ang, ang, ang)
def test_euler_to_dcm_is_the_explicit_product_and_orthonormal(seq, a1, a2, a3):
    m = np.asarray(F.euler_to_dcm(jnp.array([a1, a2, a3]), seq))
    np.testing.assert_allclose(m, explicit(seq, (a1, a2, a3)), atol=1e-14)
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-14)
    assert abs(np.linalg.det(m) - 1.0) < 1e-13


@SETTINGS
@given(st.sampled_from(TAIT_BRYAN), ang, mid, ang)
def test_angle_matrix_angle_round_trip(seq, a1, a2, a3):
    back = np.asarray(F.dcm_to_euler(F.euler_to_dcm(jnp.array([a1, a2, a3]), seq), seq))
    np.testing.assert_allclose(back, [a1, a2, a3], atol=1e-9)


@SETTINGS
@given(st.sampled_from(TAIT_BRYAN), ang, st.sampled_from([-1.0, 1.0]), ang)
def test_gimbal_lock_matrix_is_reproduced(seq, a1, sign, a3):
    m = explicit(seq, (a1, sign * math.pi / 2, a3))
    back = np.asarray(F.dcm_to_euler(jnp.asarray(m), seq))
    assert back[2] == 0.0                       # convention at the singularity
    assert abs(back[1] - sign * math.pi / 2) < 1e-7
    np.testing.assert_allclose(explicit(seq, back), m, atol=1e-9)


def test_quadrant_conventions_for_angles_outside_them():
    # middle angle beyond 90°: the decomposition picks the equivalent triple with |a2| <= 90°
    a = (2.5, 2.0, -1.0)
    m = explicit("YZX", a)
    back = np.asarray(F.dcm_to_euler(jnp.asarray(m), "YZX"))
    assert -math.pi / 2 <= back[1] <= math.pi / 2
    assert all(-math.pi < b <= math.pi for b in (back[0], back[2]))
    np.testing.assert_allclose(explicit("YZX", back), m, atol=1e-12)
    np.testing.assert_allclose(back, [2.5 - math.pi, math.pi - 2.0, -1.0 + math.pi], atol=1e-12)


def test_sequence_validation():
    with pytest.raises(ValueError):
        F.euler_to_dcm(jnp.zeros(3), "XXY")
    with pytest.raises(ValueError):
        F.euler_to_dcm(jnp.zeros(3), "ABC")
    with pytest.raises(ValueError):
        F.dcm_to_euler(jnp.eye(3), "ZXZ")


def test_jit_and_vmap():
    rng = np.random.default_rng(1)
    a = rng.uniform(-1.5, 1.5, (8, 3))
    m = jax.vmap(lambda x: F.euler_to_dcm(x, "YZX"))(jnp.asarray(a))
    back = jax.jit(lambda mm: F.dcm_to_euler(mm, "YZX"))(m)
    np.testing.assert_allclose(np.asarray(back), a, atol=1e-12)
    np.testing.assert_allclose(np.asarray(F.dcm_to_euler(m, "YZX")), a, atol=1e-12)  # batched eager


def test_wrap():
    np.testing.assert_allclose(float(F.wrap_to_pi(3 * math.pi)), math.pi, atol=1e-12)
    np.testing.assert_allclose(float(F.wrap_to_pi(-math.pi)), math.pi, atol=1e-12)
    np.testing.assert_allclose(float(F.wrap_to_2pi(-0.5)), 2 * math.pi - 0.5, atol=1e-12)


# --- sheet L: platform and gimbals --------------------------------------------------------------

@SETTINGS
@given(ang, mid, ang)
def test_platform_and_gimbal_sequence_yzx(theta, psi, phi):
    ref = rx(phi) @ rz(psi) @ ry(theta)  # θ about Y, ψ about new Z, φ about new X (seed §A.1.a)
    for fn in (F.platform_dcm, F.gimbal_dcm, F.body_dcm):
        np.testing.assert_allclose(np.asarray(fn(theta, psi, phi)), ref, atol=1e-14)
    # first row of the seed's (L-11) Q_ij: [cos ψ cos θ, sin ψ, −cos ψ sin θ]
    np.testing.assert_allclose(ref[0], [math.cos(psi) * math.cos(theta), math.sin(psi),
                                        -math.cos(psi) * math.sin(theta)], atol=1e-14)
    for inv in (F.gimbal_angles, F.platform_angles, F.body_angles):
        np.testing.assert_allclose(np.asarray(inv(jnp.asarray(ref))), [theta, psi, phi], atol=1e-9)


def test_caged_gimbals_read_zero():
    np.testing.assert_allclose(np.asarray(F.gimbal_angles(jnp.eye(3))), 0.0, atol=1e-15)


@SETTINGS
@given(ang, st.floats(-1.3, 1.3), ang, st.lists(st.floats(-1e-2, 1e-2), min_size=3, max_size=3))
def test_euler_rates_match_seed_l13(theta, psi, phi, w):
    wx, wy, wz = w
    rates = np.asarray(F.euler_rates(jnp.array([theta, psi, phi]), jnp.array(w), "YZX"))
    k = wy * math.cos(phi) - wz * math.sin(phi)
    l13 = [k / math.cos(psi), wz * math.cos(phi) + wy * math.sin(phi), wx - math.tan(psi) * k]
    np.testing.assert_allclose(rates, l13, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("seq", TAIT_BRYAN)
def test_euler_rates_against_finite_difference_kinematics(seq):
    a = np.array([0.4, -0.7, 1.9])
    w = np.array([0.02, -0.03, 0.05])
    rates = np.asarray(F.euler_rates(jnp.asarray(a), jnp.asarray(w), seq))
    h = 1e-6
    mdot = (explicit(seq, a + h * rates) - explicit(seq, a - h * rates)) / (2 * h)
    m = explicit(seq, a)
    skew_w = -mdot @ m.T          # ṁ = −[ω×] m for r_final = m r_start
    np.testing.assert_allclose([skew_w[2, 1], skew_w[0, 2], skew_w[1, 0]], w, atol=1e-9)


# --- sheet J: drives --------------------------------------------------------------------------

def test_film_strip_matrix_is_seed_1_24():
    om, i = 0.7, 2.9
    c, s, ci, si = math.cos(om), math.sin(om), math.cos(i), math.sin(i)
    seed = np.array([[c, s, 0], [-s * ci, ci * c, si], [s * si, -si * c, ci]])
    np.testing.assert_allclose(np.asarray(F.film_strip_dcm(om, i)), seed, atol=1e-14)
    np.testing.assert_allclose(np.asarray(F.geographic_from_inertial_dcm(0.3)), rz(0.3), atol=1e-15)


def test_terrain_from_film_is_seed_j8():
    th, de = -1.1, 0.4
    ct, st_, cd, sd = math.cos(th), math.sin(th), math.cos(de), math.sin(de)
    seed = np.array([[ct * cd, cd * st_, sd], [-st_, ct, 0], [-sd * ct, -sd * st_, cd]])
    np.testing.assert_allclose(np.asarray(F.terrain_from_film_dcm(th, de)), seed, atol=1e-14)
    # X_T along the radius: a point at film longitude θ, latitude δ has r_T = (r, 0, 0)
    r_f = np.array([cd * ct, cd * st_, sd])
    np.testing.assert_allclose(seed @ r_f, [1, 0, 0], atol=1e-14)


def test_mep_optics_zero_angles_and_line_of_sight():
    m0 = np.asarray(F.mep_optics_dcm(0.0, 0.0, 0.0))
    # x_pq = z_T, y_pq = y_T, z_pq = −x_T (seed, MEP §b)
    np.testing.assert_allclose(m0, [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-15)
    psi, sig, phi = 0.8, 1.2, -0.3
    m = np.asarray(F.mep_optics_dcm(psi, sig, phi))
    los = [-math.cos(sig), math.sin(sig) * math.sin(psi), math.sin(sig) * math.cos(psi)]
    np.testing.assert_allclose(m[2], los, atol=1e-14)
    # first column as legible in the seed's (j-6): [cos φ sin σ, −sin φ sin σ, −cos σ]
    np.testing.assert_allclose(m[:, 0], [math.cos(phi) * math.sin(sig), -math.sin(phi) * math.sin(sig),
                                         -math.cos(sig)], atol=1e-14)
    # σ = 90°, ψ = 90°: looking along the horizon toward +y_T
    np.testing.assert_allclose(np.asarray(F.mep_optics_dcm(math.pi / 2, math.pi / 2, 0.0))[2], [0, 1, 0],
                               atol=1e-15)
    # the composition in words: azimuth ψ about −x_T, elevation σ about the new y, then the
    # zero-angle map to optical axes, then roll φ about the line of sight z_pq
    ref = rz(phi) @ m0 @ ry(sig) @ rx(-psi)
    np.testing.assert_allclose(m, ref, atol=1e-14)


@SETTINGS
@given(ang, st.floats(1e-2, math.pi - 1e-2), ang)
def test_mep_drive_angle_round_trip(psi, sig, phi):
    back = np.asarray(F.mep_drive_angles(F.mep_optics_dcm(psi, sig, phi)))
    np.testing.assert_allclose(back, [psi, sig, phi], atol=1e-9)


def test_post_trunnion_matrix_is_seed_j63():
    ph, th = 0.5, -0.9
    cp, sp, ct, s_t = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th)
    seed = np.array([[ct, s_t * sp, -s_t * cp], [0, cp, sp], [s_t, -ct * sp, ct * cp]])
    np.testing.assert_allclose(np.asarray(F.post_trunnion_dcm(ph, th)), seed, atol=1e-14)


@SETTINGS
@given(st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1.0))
def test_post_trunnion_angles_put_the_csm_on_rho3(rho):
    rho = np.asarray(rho)
    phi, theta = np.asarray(F.post_trunnion_angles(jnp.asarray(rho)))
    assert -math.pi / 2 <= phi <= math.pi / 2
    q = np.asarray(F.post_trunnion_dcm(phi, theta))
    # (j-10): ρ'_B = q (0, 0, ρ'_LS)
    np.testing.assert_allclose(q @ [0, 0, np.linalg.norm(rho)], rho, atol=1e-9 * np.linalg.norm(rho))


def test_window_raster_sequence_j72():
    th, ph, ps = 0.3, -0.2, 1.4
    np.testing.assert_allclose(np.asarray(F.window_raster_dcm(th, ph, ps)), rz(ps) @ rx(ph) @ ry(th), atol=1e-14)


def test_csm_docking_gimbals_j11_and_j60():
    g0 = np.asarray(F.csm_docking_gimbal_dcm(0.0, 0.0, 0.0))
    # zero gimbals: x_B/C = ρ3, y_B/C = ρ2, z_B/C = −ρ1
    np.testing.assert_allclose(g0, [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-15)
    ps, th, ph = 0.6, -0.4, 2.2
    g = np.asarray(F.csm_docking_gimbal_dcm(ps, th, ph))
    np.testing.assert_allclose(g, rx(ph) @ ry(th) @ rz(ps) @ g0, atol=1e-14)
    # outer gimbal about −ρ1: with θ = φ = 0, ψ turns the body about the table's −ρ1 axis
    g_psi = np.asarray(F.csm_docking_gimbal_dcm(ps, 0.0, 0.0))
    np.testing.assert_allclose(g_psi @ [-1, 0, 0], [0, 0, 1], atol=1e-14)      # z_B/C stays −ρ1
    np.testing.assert_allclose(g[:, 0], [math.sin(th), -math.sin(ph) * math.cos(th), -math.cos(ph) * math.cos(th)],
                               atol=1e-14)
    np.testing.assert_allclose(np.asarray(F.csm_docking_gimbal_angles(jnp.asarray(g))), [ps, th, ph], atol=1e-9)


def test_csm_attitude_j62():
    ps, th, ph = 2.0, 0.7, -2.5
    ref = rx(ph) @ ry(th) @ rz(ps)
    np.testing.assert_allclose(np.asarray(F.csm_attitude_dcm(ps, th, ph)), ref, atol=1e-14)
    np.testing.assert_allclose(np.asarray(F.csm_attitude_angles(jnp.asarray(ref))), [ps, th, ph], atol=1e-9)


# --- quaternions (existing conventions) ----------------------------------------------------------

unit_quat = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1)


@SETTINGS
@given(unit_quat)
def test_quaternion_matrix_round_trip(q):
    q = np.asarray(q) / np.linalg.norm(q)
    m = np.asarray(F.quat_to_dcm(jnp.asarray(q)))
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-14)
    back = np.asarray(F.dcm_to_quat(jnp.asarray(m)))
    assert back[0] >= 0.0
    assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-12   # q and −q: same attitude
    np.testing.assert_allclose(np.asarray(F.quat_to_dcm(jnp.asarray(back))), m, atol=1e-13)


@pytest.mark.parametrize("axis,fn", [(0, rx), (1, ry), (2, rz)])
def test_axis_angle_quaternion_is_the_frame_rotation(axis, fn):
    a = 0.83
    q = np.zeros(4)
    q[0] = math.cos(a / 2)
    q[1 + axis] = math.sin(a / 2)
    np.testing.assert_allclose(np.asarray(F.quat_to_dcm(jnp.asarray(q))), fn(a), atol=1e-14)


@pytest.mark.parametrize("scale", [0.97, 1.0 + 3e-9, 1.4])
def test_a_quaternion_off_the_unit_sphere_gives_the_rotation_of_its_direction(scale):
    """``quat_to_dcm`` of c·q (an RK4 stage's quaternion is not unit) is the frame rotation of q:
    against Rodrigues' formula for q's axis and angle, written out here, and orthonormal."""
    axis = np.array([0.3, -0.5, 0.81])
    axis /= np.linalg.norm(axis)
    a = 1.1
    q = scale * np.r_[math.cos(a / 2), math.sin(a / 2) * axis]
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    f_from_body = np.eye(3) + math.sin(a) * k + (1.0 - math.cos(a)) * k @ k     # active rotation
    m = np.asarray(F.quat_to_dcm(jnp.asarray(q)))
    np.testing.assert_allclose(m, f_from_body.T, atol=2e-15)
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=2e-15)
