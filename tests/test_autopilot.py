"""Tests of the DAP (src/lemsim/lgc/autopilot.py).

References: the real 6-DOF true motion (``vehicle.dynamics.rk4_step`` with
``vehicle.propulsion.forces_and_torques``) flown in a loop here at 20 Hz with the DAP at 10 Hz;
the time-optimal accelerate/coast/decelerate closed form of the phase plane, with the couple
computed by hand from the quad geometry (2 × 100 lbf × arm); the balance of jet torque against
a DPS offset torque; the thrust line through the CG; the first-order response of the
rate-of-descent loop.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lemsim  # noqa: F401  (float64)
from lemsim import frames
from lemsim.lgc import autopilot as A
from lemsim.pgns.cdu import angle_to_counts, counts_to_angle
from lemsim.pgns.imu import euler_dcm, frame_rotation, gimbal_angles_from_dcm, rotation_vector
from lemsim.pytree import replace
from lemsim.units import DEG, FT, LBF
from lemsim.vehicle import dynamics
from lemsim.vehicle import mass as M
from lemsim.vehicle import propulsion as P
from lemsim.world.gravity import spherical_gravity
from lemsim.world.moon import MU_M3PS2, RADIUS_M

PP = P.PropulsionParams.default()
MASS = M.MassParams.default()
DP = A.DapParams.default(PP)
DT = 0.05
N_FRAMES = 800                    # 40 s
LOADS = (8_000.0, 2_376.0, 287.0)  # DPS, APS, RCS propellant (kg)
QUAD_R = 2.36                     # quad radius in the Y–Z plane (m), propulsion default


def _case(rotvec=(0, 0, 0), uv=1.0, use_est=0.0, throttle=0.0, cg_err=(0, 0, 0), cmd_pitch=0.0):
    return dict(rotvec=jnp.asarray(rotvec, jnp.float64), uv=jnp.asarray(uv), use_est=jnp.asarray(use_est),
                throttle=jnp.asarray(throttle), cg_err=jnp.asarray(cg_err, jnp.float64),
                cmd_pitch=jnp.asarray(cmd_pitch, jnp.float64))


def _pitch(a):
    """Rotation about body Y by ``a`` (exactly the identity at 0, differentiable there)."""
    c, s = jnp.cos(a), jnp.sin(a)
    return jnp.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def simulate(case):
    """The executive's loop in miniature: DAP every 2nd frame, jets split into frame duties,
    DPS at a fixed throttle with the trim gimbal driven toward the DAP's command."""
    dp = replace(DP, uv_axes=case["uv"])
    r0 = jnp.array([RADIUS_M + 15_000.0, 0.0, 0.0])
    v0 = jnp.array([0.0, 1_680.0, 0.0])
    g0 = frame_rotation(case["rotvec"])                # body = the unpitched command turned by rotvec
    cmd = _pitch(case["cmd_pitch"])
    s = dynamics.RigidState(r0, v0, frames.dcm_to_quat(g0), jnp.zeros(3), *map(jnp.asarray, LOADS))
    mp0 = M.mass_properties(MASS, *map(jnp.asarray, LOADS), 0.0)
    gim0 = A.trim_command(dp, mp0.cg_m + case["cg_err"])
    ds = A.dap_initial(g0)

    def frame(carry, k):
        s, ds, left, gim, gcmd = carry
        mp = M.mass_properties(MASS, s.dps_propellant_kg, s.aps_propellant_kg, s.rcs_propellant_kg, 0.0)
        g = frames.quat_to_dcm(s.attitude_q)
        cdu = counts_to_angle(angle_to_counts(gimbal_angles_from_dcm(g)))       # REFSMMAT = I
        g_cdu = euler_dcm(cdu)

        def dap(args):
            ds, _left, _gcmd = args
            ds, w_est = A.dap_rate_estimate(dp, ds, g_cdu, mp.inertia_kgm2)
            est = case["use_est"] > 0.5
            return A.dap_update(dp, ds, cmd, jnp.where(est, g_cdu, g), jnp.where(est, w_est, s.omega_body_radps),
                                mp.inertia_kgm2, mp.cg_m + case["cg_err"])

        ds, left, gcmd = jax.lax.cond(k % 2 == 0, dap, lambda a: a, (ds, left, gcmd))
        commanded = jnp.where(k % 2 == 0, left, -1.0)
        gim = P.dps_gimbal_response(PP, gim, gcmd, DT)
        on = jnp.minimum(left, DT)
        c = dynamics.Controls(case["throttle"], gim, jnp.asarray(0.0), on / DT, jnp.asarray(0.0))
        _, tau_dps, _, _, _ = P.forces_and_torques(PP, mp.cg_m, case["throttle"], gim, 0.0, jnp.zeros(16), 0.0)
        _, tau_jets, _, _, _ = P.forces_and_torques(PP, mp.cg_m, 0.0, gim, 0.0, on / DT, 0.0)
        s = dynamics.rk4_step(s, c, MASS, PP, spherical_gravity(MU_M3PS2), DT)
        e = A.attitude_error(cmd, frames.quat_to_dcm(s.attitude_q))
        return (s, ds, left - on, gim, gcmd), (e, s.omega_body_radps, commanded, tau_dps, tau_jets, gcmd)

    _, out = jax.lax.scan(frame, (s, ds, jnp.zeros(16), gim0, gim0), jnp.arange(N_FRAMES))
    return out


CASES = {
    "x": _case((10 * DEG, 0, 0)),
    "y": _case((0, 10 * DEG, 0)),
    "z": _case((0, 0, 10 * DEG)),
    "y_xyz_axes": _case((0, 10 * DEG, 0), uv=0.0),
    "y_cdu_estimator": _case((0, 10 * DEG, 0), use_est=1.0),
    "disturbed": _case((3 * DEG, -2 * DEG, 1 * DEG), throttle=0.3, cg_err=(0.0, 0.006, -0.008)),
}


@pytest.fixture(scope="module")
def runs():
    batch = {k: jnp.stack([c[k] for c in CASES.values()]) for k in next(iter(CASES.values()))}
    out = jax.jit(jax.vmap(simulate))(batch)
    names = list(CASES)
    return {n: tuple(np.asarray(o[i]) for o in out) for i, n in enumerate(names)}


def axes_of(name):
    return A.AXES_XYZ if float(CASES[name]["uv"]) < 0.5 else A.AXES_UV


def control_accel_by_hand(axis, uv):
    """α about a control axis from the quad geometry written out: a 2-jet couple of 100 lbf at an
    arm of 2 r_q/√2 (P, Y, Z) or 2 r_q (U, V, diagonal quads), over aᵀ I a."""
    mp = M.mass_properties(MASS, *LOADS, 0.0)
    inertia = np.asarray(mp.inertia_kgm2)
    arm = 2.0 * QUAD_R if (uv and axis[0] == 0.0) else 2.0 * QUAD_R / math.sqrt(2.0)
    return 100.0 * LBF * arm / (axis @ inertia @ axis)


def closed_form_time(distance, alpha, w_max, f_d):
    """Accelerate at α, coast at ω_max if reached, decelerate at f_d α to rest."""
    wp = math.sqrt(distance / (1 / (2 * alpha) + 1 / (2 * f_d * alpha)))
    if wp <= w_max:
        return wp / alpha + wp / (f_d * alpha)
    coast = (distance - w_max ** 2 / (2 * alpha) - w_max ** 2 / (2 * f_d * alpha)) / w_max
    return w_max / alpha + coast + w_max / (f_d * alpha)


DB = float(DP.deadband_rad)
W_MAX = float(DP.max_rate_radps)
F_D = float(DP.decel_fraction)
MARGIN = 0.05 * DEG


def settle_index(err_ax, limit):
    outside = np.any(np.abs(err_ax) > limit, axis=1)
    idx = np.nonzero(outside)[0]
    return 0 if idx.size == 0 else idx[-1] + 1


@pytest.mark.parametrize("name", ["x", "y", "z", "y_xyz_axes", "y_cdu_estimator"])
def test_ten_degree_error_nulled_within_closed_form_time(runs, name):
    e, w, _, _, _, _ = runs[name]
    axes = axes_of(name)
    uv = float(CASES[name]["uv"]) > 0.5
    e_ax = e @ axes.T
    e0 = axes @ np.asarray(CASES[name]["rotvec"])
    bound = 0.0
    for a in range(3):
        dist = abs(e0[a]) - DB
        if dist > 0:
            alpha = control_accel_by_hand(axes[a], uv)
            bound = max(bound, closed_form_time(dist, alpha, W_MAX, F_D))
    slack = 1.5 if name == "y_cdu_estimator" else 1.2
    k = settle_index(e_ax, DB + MARGIN)
    assert k * DT <= slack * bound + 0.3, (k * DT, bound)
    assert k < N_FRAMES - 200                      # then ≥ 10 s inside the dead band
    # rates stay within the limit (one DAP cycle of acceleration over it at most)
    w_ax = w @ axes.T
    alpha_max = max(control_accel_by_hand(ax, uv) for ax in axes)
    assert np.abs(w_ax).max() <= W_MAX + alpha_max * float(DP.cycle_s)
    # 2 s after entering the dead band the vehicle drifts inside it: rates below the rate dead
    # band, or the switching parabola's rate at DB + margin where an edge pulse turns it back
    lc_rate = float(DP.rate_deadband_radps) + math.sqrt(2 * F_D * alpha_max * MARGIN)
    assert np.abs(w_ax[k + 40:]).max() <= lc_rate + alpha_max * float(DP.min_impulse_s)


@pytest.mark.parametrize("name", ["x", "y", "z"])
def test_cross_coupling_small(runs, name):
    """A single-axis error moves the other body axes by < 0.1°."""
    e, *_ = runs[name]
    a = "xyz".index(name)
    others = np.delete(e, a, axis=1)
    assert np.abs(others).max() < 0.1 * DEG
    assert np.abs(e[:, a]).max() <= 10 * DEG + 1e-9


@pytest.mark.parametrize("name", list(CASES))
def test_minimum_impulse_respected(runs, name):
    _, _, cmd, _, _, _ = runs[name]
    on = cmd[cmd >= 0.0]
    fired = on[on > 0.0]
    assert fired.size > 0
    assert fired.min() >= float(DP.min_impulse_s) - 1e-12
    assert fired.max() <= float(DP.cycle_s) + 1e-12


def test_limit_cycle_against_dps_offset_torque(runs):
    """DPS at 30 % with a CG estimate 1 cm off: the trim leaves an offset torque; after settling the
    error stays in the dead band, the jets keep pulsing, and their mean torque cancels the offset."""
    e, _, cmd, tau_dps, tau_jets, _ = runs["disturbed"]
    e_ax = e @ A.AXES_UV.T
    k = settle_index(e_ax, DB + MARGIN)
    assert k * DT < 15.0
    late = slice(N_FRAMES // 2, N_FRAMES)
    pulses = np.sum(np.any(cmd[late] > 0.0, axis=1))
    assert pulses >= 5                              # a limit cycle, not a rest
    mean_dps = tau_dps[late].mean(0)
    mean_jets = tau_jets[late].mean(0)
    assert np.linalg.norm(mean_dps) > 50.0          # a real disturbance (N m)
    assert np.linalg.norm(mean_jets + mean_dps) <= 0.1 * np.linalg.norm(mean_dps)


@pytest.mark.parametrize("uv", [1.0, 0.0])
def test_jet_selection_pure_couples(uv):
    """Every selected pair: no net force, torque along ±its control axis, at any CG."""
    dp = replace(DP, uv_axes=jnp.asarray(uv))
    axes, select, _ = A._tables(dp)
    axes, select = np.asarray(axes), np.asarray(select)
    for cg in (np.array([3.0, 0.0, 0.0]), np.array([3.4, 0.05, -0.1])):
        for a in range(3):
            for s, sign in enumerate((1.0, -1.0)):
                for k in range(2):
                    jets = select[a, s, k]
                    if jets.sum() == 0:
                        continue
                    f, tau, *_ = P.forces_and_torques(PP, jnp.asarray(cg), 0.0, jnp.zeros(2), 0.0,
                                                      jnp.asarray(jets), 0.0)
                    f, tau = np.asarray(f), np.asarray(tau)
                    assert np.linalg.norm(f) < 1e-9
                    assert np.dot(tau, sign * axes[a]) / np.linalg.norm(tau) > 1.0 - 1e-12
                    assert np.linalg.norm(tau) == pytest.approx(
                        100 * LBF * (2 * QUAD_R if (uv and a > 0) else 2 * QUAD_R / math.sqrt(2)), rel=1e-6)


def test_dap_torque_sign_and_failed_jet_fallback():
    mp = M.mass_properties(MASS, *map(jnp.asarray, LOADS), 0.0)
    for axis in range(3):
        for sign in (1.0, -1.0):
            rv = np.zeros(3)
            rv[axis] = sign * 2.0 * DEG
            g = frame_rotation(jnp.asarray(rv))
            _, jets, _ = A.dap_update(DP, A.dap_initial(g), jnp.eye(3), g, jnp.zeros(3), mp.inertia_kgm2, mp.cg_m)
            tau = np.asarray(A.jet_torque(PP, mp.cg_m, jets, DP.cycle_s))
            assert tau[axis] * sign < 0.0                  # torque opposes the error
            assert np.linalg.norm(np.delete(tau, axis)) < 0.75 * abs(tau[axis]) + 1e-9
    # +X error needs −X torque; fail one jet of the primary −X pair: the other pair fires
    rv = jnp.array([2.0 * DEG, 0.0, 0.0])
    g = frame_rotation(rv)
    prim = np.nonzero(np.asarray(DP.select_uv[0, 1, 0]))[0]
    failed = jnp.zeros(16).at[int(prim[0])].set(1.0)
    dp = replace(DP, jet_failed=failed)
    _, jets, _ = A.dap_update(dp, A.dap_initial(g), jnp.eye(3), g, jnp.zeros(3), mp.inertia_kgm2, mp.cg_m)
    jets = np.asarray(jets)
    assert jets[prim].max() == 0.0
    alt = np.nonzero(np.asarray(DP.select_uv[0, 1, 1]))[0]
    assert np.all(jets[alt] > 0.0)
    tau = np.asarray(A.jet_torque(PP, mp.cg_m, jnp.asarray(jets), DP.cycle_s))
    assert tau[0] < 0.0
    # four-jet P axis: both pairs, twice the torque
    dp4 = replace(DP, four_jet=jnp.array([1.0, 0.0, 0.0]))
    _, j2, _ = A.dap_update(DP, A.dap_initial(g), jnp.eye(3), g, jnp.zeros(3), mp.inertia_kgm2, mp.cg_m)
    _, j4, _ = A.dap_update(dp4, A.dap_initial(g), jnp.eye(3), g, jnp.zeros(3), mp.inertia_kgm2, mp.cg_m)
    assert np.sum(np.asarray(j4) > 0) == 2 * np.sum(np.asarray(j2) > 0) == 4


def test_trim_command_points_thrust_through_cg_estimate():
    for cg in (np.array([3.0, 0.02, -0.05]), np.array([2.6, -0.05, 0.04])):
        gim = A.trim_command(DP, jnp.asarray(cg))
        _, tau, *_ = P.forces_and_torques(PP, jnp.asarray(cg), 0.5, gim, 0.0, jnp.zeros(16), 0.0)
        assert np.linalg.norm(np.asarray(tau)) < 1e-8
    far = A.trim_command(DP, jnp.array([2.0, 0.5, 0.0]))     # beyond ±6°: limited
    assert np.all(np.abs(np.asarray(far)) <= 6 * DEG + 1e-15)


def test_rate_of_descent_clicks_and_response():
    rod = A.rod_initial(-3.0)
    rod = A.rod_update(DP, rod, 4.0)
    assert float(rod.hdot_cmd_mps) == pytest.approx(-3.0 + 4 * FT, abs=1e-12)
    rod = A.rod_update(DP, rod, -2.0)
    assert float(rod.hdot_cmd_mps) == pytest.approx(-3.0 + 2 * FT, abs=1e-12)
    assert float(A.rod_update(DP, rod, 500.0).hdot_cmd_mps) == pytest.approx(30 * FT)
    # vertical point mass with thrust acceleration = the ROD command: ḣ → ḣ_cmd with τ_ROD
    g = 1.62
    hdot, dt = -3.0, 1e-3
    cmd = float(rod.hdot_cmd_mps)
    for _ in range(3000):
        hdot += (float(A.rod_vertical_accel(DP, rod, hdot, g)) - g) * dt
    expect = cmd + (-3.0 - cmd) * math.exp(-3.0 / float(DP.rod_tau_s))
    assert hdot == pytest.approx(expect, abs=2e-3)
    thr = float(A.rod_throttle(DP, rod, cmd, g, 7_000.0, math.cos(10 * DEG), 46_706.0))
    assert thr == pytest.approx(7_000.0 * g / (math.cos(10 * DEG) * 46_706.0), rel=1e-12)


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_translation_jets_push_along_the_controller_axis(axis, sign):
    """TTCA: the selected jets' thrusts sum to a force along ±axis (4 jets along X, 2 along Y or
    Z) and their torque about the thrust axis X cancels (roll-free translation); a jet the DAP
    knows failed is not used."""
    from lemsim.lgc.autopilot import DapParams, translation_jets

    pp = P.PropulsionParams.default()
    dap = DapParams.default(pp)
    ttca = np.zeros(3)
    ttca[axis] = sign
    on = np.asarray(translation_jets(dap, jnp.asarray(ttca)))
    dirs = np.asarray(pp.rcs_jet_direction)
    pos = np.asarray(pp.rcs_jet_position_m)
    force = (on[:, None] * dirs).sum(0)
    expect = np.zeros(3)
    expect[axis] = sign * (4 if axis == 0 else 2)
    np.testing.assert_allclose(force, expect, atol=1e-12)
    torque_x = (on[:, None] * np.cross(pos, dirs)).sum(0)[0]
    assert abs(torque_x) < 1e-9
    first = int(np.argmax(on))
    failed = np.asarray(translation_jets(replace(dap, jet_failed=jnp.zeros(16).at[first].set(1.0)),
                                         jnp.asarray(ttca)))
    assert failed[first] == 0.0 and failed.sum() == on.sum() - 1


@pytest.mark.parametrize("alpha_dps2", [4.0, 35.0])          # descent stage; light ascent stage
def test_no_pulse_that_would_overshoot_the_rate_error(alpha_dps2):
    """DAP-4a: inside the attitude dead band (target rate 0) a pulse is fired only when the rate
    error it leaves, |Δω − α t| with t ≥ t_min, is smaller than the one it corrects. For a
    minimum pulse that is |Δω| > ½ α t_min (closed form); above the rate dead band either way."""
    acc = alpha_dps2 * DEG
    tmin, rdb = float(DP.min_impulse_s), float(DP.rate_deadband_radps)
    edot = jnp.linspace(-1.5, 1.5, 3001) * DEG                  # rate errors, e = 0
    t_signed, _ = jax.vmap(lambda w: A.phase_plane(DP, 0.0, w, acc, acc))(edot)
    t_signed, edot = np.asarray(t_signed), np.asarray(edot)
    dw = -edot                                                   # Δω = ω_t − ė, ω_t = 0
    after = np.abs(dw - np.sign(t_signed) * acc * np.abs(t_signed))
    fired = t_signed != 0.0
    assert fired.any() and (~fired).any()
    assert np.all(after[fired] < np.abs(dw[fired]))              # every pulse reduces the error
    threshold = max(rdb, 0.5 * acc * tmin)
    assert np.all(fired == (np.abs(dw) > threshold))
    if alpha_dps2 < 10.0:                                        # the descent stage: unchanged
        assert threshold == rdb


def test_the_on_time_keeps_the_relays_value_and_takes_a_linear_controllers_derivative():
    """DAP-9: the signed on-time is the relay's (none inside both dead bands; the pulse that nulls
    the rate error outside them), its derivative −(k_p δe + k_r δė) Δt / ᾱ on either side."""
    acc_p, acc_m = 4.0 * DEG, 3.0 * DEG
    kp, kr, dt = float(DP.tangent_attitude_gain_per_s2), float(DP.tangent_rate_gain_per_s), float(DP.cycle_s)
    for e, edot, fires in ((0.1 * DEG, 0.02 * DEG, False), (0.1 * DEG, -0.3 * DEG, True)):
        (t, _), (dt_, _) = jax.jvp(lambda e_, w_: A.phase_plane(DP, e_, w_, acc_p, acc_m),
                                   (jnp.asarray(e), jnp.asarray(edot)), (jnp.asarray(1.0), jnp.asarray(0.5)))
        if fires:                       # Δω = −ė (ω_t 0 inside the attitude dead band) at α₊
            assert float(t) == pytest.approx(max(-edot / acc_p, float(DP.min_impulse_s)), rel=1e-12)
        else:
            assert float(t) == 0.0
        assert float(dt_) == pytest.approx(-(kp * 1.0 + kr * 0.5) * dt / (0.5 * (acc_p + acc_m)), rel=1e-12)


def test_a_jet_that_does_not_fire_takes_the_couples_symmetric_derivative():
    """DAP-9: with no pulse the jets' derivative is +½ δt on the + couple and −½ δt on the −, so
    the torque's derivative is that of δt on one couple (opposite couples) and the propellant's 0."""
    uses = jnp.zeros((6, 16)).at[2, jnp.array([1, 5])].set(1.0).at[3, jnp.array([2, 6])].set(1.0)  # axis 1
    _, d = jax.jvp(A.jets_through_zero, (jnp.zeros(16), jnp.zeros(3), uses),
                   (jnp.zeros(16), jnp.array([0.0, 0.04, 0.0]), jnp.zeros((6, 16))))
    d = np.asarray(d)
    np.testing.assert_array_equal(d[[1, 5]], 0.02)
    np.testing.assert_array_equal(d[[2, 6]], -0.02)
    assert np.count_nonzero(d) == 4 and d.sum() == 0.0
    # a jet that fires keeps its own derivative
    _, d2 = jax.jvp(A.jets_through_zero, (jnp.zeros(16).at[1].set(0.03), jnp.zeros(3), uses),
                    (jnp.zeros(16).at[1].set(7.0), jnp.array([0.0, 0.04, 0.0]), jnp.zeros((6, 16))))
    assert float(d2[1]) == 7.0 and float(d2[5]) == 0.02


@pytest.fixture(scope="module")
def command_step():
    """The disturbed hold on the CDU rate estimate: the derivative along the commanded pitch, and
    two runs of the values at command pitch 0 and 0.5°."""
    base = {**CASES["disturbed"], "use_est": jnp.asarray(1.0)}

    def push(case):
        return jax.jvp(lambda a: simulate({**case, "cmd_pitch": a}), (case["cmd_pitch"],), (jnp.asarray(1.0),))

    (_, tan) = jax.jit(push)(base)
    runs = jax.jit(jax.vmap(simulate))({k: jnp.stack([v, v]) for k, v in base.items()} | {
        "cmd_pitch": jnp.array([0.0, 0.5 * DEG])})
    return np.asarray(tan[0]), [np.asarray(runs[0][i]) for i in range(2)]


def test_the_mean_attitude_follows_the_command_as_the_limit_cycle_does(command_step):
    """A step of the command: the limit cycle moves with it, so the attitude error's mean over the
    last 20 s is the same at 0 and 0.5° (the values: two runs); its derivative (DAP-9) starts at
    ∓1 per unit pitch and settles to 0 within a second, without overshoot: the sampled loop's
    design (an integrated lag of 0.20 s in its one-axis model; the gains in lgc/autopilot.py). With
    the relay's own derivative the attitude followed only from pulse to pulse; with the earlier
    ω = 1.5 rad/s law it took 6 s (a lag of 1.1 s)."""
    de, (e0, e1) = command_step
    late = slice(N_FRAMES // 2, N_FRAMES)
    shift = np.abs(e1[late].mean(0) - e0[late].mean(0))
    assert shift.max() < 0.1 * (0.5 * DEG), shift / DEG          # the values: the cycle moved with it
    # the first frame: the body has moved by no more than the law's first impulse over half a frame
    # (k_p e Δt for DT / 2: 0.16 of the step)
    first_move = float(DP.tangent_attitude_gain_per_s2) * float(DP.cycle_s) * DT / 2.0
    assert 1.0 - first_move - 0.05 <= abs(de[0, 1]) <= 1.0, de[0, 1]
    settled = np.abs(de[int(1.0 / DT):, 1])
    assert settled.max() < 0.01, settled.max()                     # within 1 s, and it stays there
    assert de[:, 1].max() < 0.05, de[:, 1].max()                   # no overshoot to speak of
    lag = np.sum(np.abs(de[:, 1])) * DT                            # the step's integrated lag (s)
    assert lag < 0.25, lag


def test_the_derivative_models_error_is_the_body_rotation_from_the_command():
    """DAP-9 (:func:`body_deviation`): the derivative of the error rotation vector e, taken as the
    body-axis rotation δφ with exp(−[(e + δe)×]) = exp(−[δφ×]) exp(−[e×]) — against that product
    formed with the rotation matrices and read back (``frame_rotation``, ``rotation_vector``), from
    0 to 172°; at 172° the plain δe is δφ turned by about 86°."""
    rng = np.random.default_rng(19)
    for ang in (1e-7, 0.3, 2.0, 3.0):
        axis = rng.normal(size=3)
        e = jnp.asarray(axis / np.linalg.norm(axis) * ang)
        de = jnp.asarray(rng.normal(size=3))
        _, dphi = jax.jvp(A.body_deviation, (e,), (de,))
        h = 1e-6
        m = frame_rotation(e + h * de) @ frame_rotation(e).T
        np.testing.assert_allclose(np.asarray(dphi), np.asarray(rotation_vector(m)) / h, rtol=2e-5, atol=1e-9)
        if ang == 3.0:
            d, p_ = np.asarray(de), np.asarray(dphi)
            perp = lambda v: v - np.dot(v, axis) * axis / np.dot(axis, axis)
            cos = np.dot(perp(d), perp(p_)) / (np.linalg.norm(perp(d)) * np.linalg.norm(perp(p_)))
            assert cos < 0.2, cos                                    # turned by ≈ 86°


def test_a_slew_at_the_rate_limit_holds_the_rate_in_derivative():
    """DAP-9: far outside the dead band the phase plane's target rate is the rate limit, whatever
    the error, so the on-time's derivative has no attitude term: −k_r δė Δt / ᾱ; nearer, on the
    parabola, both terms."""
    acc_p, acc_m = 4.0 * DEG, 3.0 * DEG
    kp, kr, dt = float(DP.tangent_attitude_gain_per_s2), float(DP.tangent_rate_gain_per_s), float(DP.cycle_s)
    abar = 0.5 * (acc_p + acc_m)
    for e, slewing in ((30.0 * DEG, True), (0.5 * DEG, False)):
        v = math.sqrt(2.0 * float(DP.decel_fraction) * acc_p * (e - float(DP.deadband_rad)))
        assert (v >= float(DP.max_rate_radps)) == slewing
        (_, _), (dt_, _) = jax.jvp(lambda e_, w_: A.phase_plane(DP, e_, w_, acc_p, acc_m),
                                   (jnp.asarray(e), jnp.asarray(0.0)), (jnp.asarray(1.0), jnp.asarray(0.5)))
        want = -((0.0 if slewing else kp) * 1.0 + kr * 0.5) * dt / abar
        assert float(dt_) == pytest.approx(want, rel=1e-12)


@pytest.fixture(scope="module")
def throttle_tangents():
    """The "disturbed" hold (DPS offset torque through a 1 cm CG-estimate error), true rates and
    the CDU rate estimate, pushed forward along the throttle (the offset torque ∝ throttle)."""
    cases = [{**CASES["disturbed"], "use_est": jnp.asarray(u)} for u in (0.0, 1.0)]
    batch = {k: jnp.stack([c[k] for c in cases]) for k in cases[0]}

    def push(case):
        return jax.jvp(lambda thr: simulate({**case, "throttle": thr}), (case["throttle"],), (jnp.asarray(1.0),))

    out, tan = jax.jit(jax.vmap(push))(batch)
    return [(tuple(np.asarray(o[i]) for o in out), tuple(np.asarray(t[i]) for t in tan)) for i in range(2)]


@pytest.mark.parametrize("i", [0, 1], ids=["true_rates", "cdu_estimate"])
def test_the_hold_derivative_balances_the_offset_torque_and_stays_bounded(throttle_tangents, i):
    """The relay hold's derivative (DAP-9) against the torque balance of a limit cycle: the jets'
    mean torque cancels the DPS offset torque (test above), so its derivative along the throttle
    is minus the offset torque's; the attitude rides the dead band's edge whatever the torque, so
    its derivative stays small, and on the CDU estimate its mean goes to 0. (With the parabola's own
    slope the tangents grew to 10³⁵ in 40 s; with no attitude derivative, the attitude's grew
    without bound, 0.27 rad per unit throttle at 40 s.)"""
    _, (de, _dw, _, dtau_dps, dtau_jets, _) = throttle_tangents[i]
    late = slice(N_FRAMES // 2, N_FRAMES)
    d_dps, d_jets = dtau_dps[late].mean(0), dtau_jets[late].mean(0)
    assert np.linalg.norm(d_dps) > 100.0            # N m per unit throttle: a real sensitivity
    assert np.linalg.norm(d_jets + d_dps) <= 0.05 * np.linalg.norm(d_dps), (d_jets, d_dps)
    # bounded, and no larger in the last 10 s than in the 10 s before
    tail, before = np.abs(de[-200:]).max(), np.abs(de[-400:-200]).max()
    assert tail <= 0.05 and tail <= 1.5 * before, (tail, before)
    if i == 1:
        # the relay holds the attitude at the dead band's edge whatever the torque: no steady
        # attitude derivative, where a PD law alone keeps δα / k_p (δα = I⁻¹ δτ); the model
        # cancels the rate estimate's disturbance derivative (DAP-6's K_α loop) and has none
        inertia = np.asarray(M.mass_properties(MASS, *map(jnp.asarray, LOADS), 0.0).inertia_kgm2)
        pd_error = np.linalg.norm(np.linalg.solve(inertia, d_dps)) / float(DP.tangent_attitude_gain_per_s2)
        assert pd_error > 1e-5                          # the PD law's error would be measurable
        assert np.linalg.norm(de[late].mean(0)) <= 0.2 * pd_error, (de[late].mean(0), pd_error)


def test_the_computers_jet_chain_passes_the_models_derivative_at_zero_on_times():
    """DAP-9 through the LGC (``lgc.computer._dap_cycle``): the jets the computer commands carry the
    DAP's own on-time derivative (``DapState.jet_on_times_s``) — at a jet that does not fire, the
    couples' ±½ δt — not half of it, where a translation request of 0 meets the attitude's 0 (a
    maximum's derivative splits a tie). Pushed along the CDU's X angle in the descent scenario's
    first DAP cycle."""
    from lemsim.lgc import computer as lc
    from lemsim.lgc.hardware import CrewInputs, Discretes, LgcInputs, LrReading
    from lemsim.sim import scenario as sc

    built = sc.build(sc.load("descent"))
    p, s = built.params, built.state
    frame = jnp.asarray(0, s.frame.dtype)

    def through_computer(dx):
        ang = counts_to_angle(s.imu.cdu_counts) + jnp.stack([0.0, 0.0, dx])
        inp = LgcInputs(time_s=jnp.asarray(0.0), pipa_counts=s.imu.pipa.counts, cdu_counts=angle_to_counts(ang),
                        lr=LrReading.none(), crew=CrewInputs.none(), discretes=Discretes.none())
        ls = lc.lgc_frame(p.lgc, s.lgc, inp, frame, p.dt_s, s.refsmmat)
        return ls.jets_s, ls.dap.jet_on_times_s

    (jets, dap_jets), (djets, ddap) = jax.jvp(through_computer, (jnp.asarray(0.0),), (jnp.asarray(1.0),))
    jets, dap_jets, djets, ddap = map(np.asarray, (jets, dap_jets, djets, ddap))
    quiet = (dap_jets == 0.0) & (jets == 0.0)                       # neither the DAP nor a translation fires
    assert quiet.sum() >= 4 and np.abs(ddap[quiet]).max() > 1e-4    # and the model moves them
    np.testing.assert_allclose(djets[quiet], ddap[quiet], rtol=1e-12, atol=0.0)
