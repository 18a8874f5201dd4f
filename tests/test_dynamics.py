"""True motion: conservation laws, closed forms and the rocket equation."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lemsim import frames
from lemsim.lgc.kepler import kepler_universal
from lemsim.pytree import replace
from lemsim.sim import scenario
from lemsim.sim.run import RunConfig, run
from lemsim.sim.state import Inputs
from lemsim.sim.step import step
from lemsim.vehicle import dynamics
from lemsim.vehicle.mass import MassParams, mass_properties
from lemsim.vehicle.propulsion import PropulsionParams
from lemsim.world.gravity import spherical_gravity


@pytest.fixture(scope="module")
def coast_run():
    built = scenario.build(scenario.load("coast"))
    # these tests check two-body physics: spherical truth explicitly (the built-ins fly J2/C22)
    built = dataclasses.replace(built, params=replace(built.params, gravity=spherical_gravity()))
    cfg = RunConfig(frames_per_record=200, records_per_chunk=50, duration_s=7200.0)
    _, _, tel = run(built.params, built.state, cfg)
    return built, tel


def test_orbit_conserves_energy_and_momentum(coast_run):
    built, tel = coast_run
    mu = float(built.params.mu_m3ps2)
    r = np.stack([tel[f"true.position_{a}_m"] for a in "xyz"], -1)
    v = np.stack([tel[f"true.velocity_{a}_mps"] for a in "xyz"], -1)
    energy = 0.5 * np.sum(v * v, -1) - mu / np.linalg.norm(r, axis=-1)
    h = np.cross(r, v)
    assert tel["time_s"][-1] == pytest.approx(7200.0)
    assert np.max(np.abs(energy / energy[0] - 1.0)) <= 1e-9
    assert np.max(np.linalg.norm(h - h[0], axis=-1)) / np.linalg.norm(h[0]) <= 1e-9


def test_integrator_agrees_with_kepler_after_one_orbit(coast_run):
    built, tel = coast_run
    r0, v0 = built.state.lem.position_m, built.state.lem.velocity_mps
    r_k, _ = kepler_universal(r0, v0, 7200.0, built.params.mu_m3ps2)
    r_i = np.array([tel[f"true.position_{a}_m"][-1] for a in "xyz"])
    assert np.linalg.norm(r_i - np.asarray(r_k)) <= 1.0


def _axisymmetric_mass() -> MassParams:
    m = MassParams.default()
    z3 = jnp.zeros(3)
    return replace(m, ascent_dry_cg_m=z3.at[0].set(4.9), aps_tank_cg_m=z3.at[0].set(4.3),
                   descent_dry_gyration_m=jnp.array([1.6, 1.4, 1.4]),
                   ascent_dry_gyration_m=jnp.array([1.1, 1.2, 1.2]))


def _free_state(omega):
    return dynamics.RigidState(
        position_m=jnp.array([2.0e6, 0.0, 0.0]), velocity_mps=jnp.zeros(3),
        attitude_q=frames.quat_normalize(jnp.array([0.9, 0.1, -0.3, 0.2])),
        omega_body_radps=jnp.asarray(omega), dps_propellant_kg=jnp.asarray(4000.0),
        aps_propellant_kg=jnp.asarray(2000.0), rcs_propellant_kg=jnp.asarray(250.0))


_NO_CONTROL = dynamics.Controls(dps_thrust_fraction=jnp.asarray(0.0), dps_gimbal_rad=jnp.zeros(2),
                                aps_on=jnp.asarray(0.0), rcs_duty=jnp.zeros(16), staged=jnp.asarray(0.0))


def _propagate(s, controls, mass_p, prop_p, mu, dt, n):
    def body(st, _):
        st = dynamics.rk4_step(st, controls, mass_p, prop_p, spherical_gravity(mu), dt)
        return st, (st.attitude_q, st.omega_body_radps)
    return jax.jit(lambda s0: jax.lax.scan(body, s0, None, length=n))(s)


def test_torque_free_body_momentum_and_quaternion_norm():
    mass_p, prop_p = MassParams.default(), PropulsionParams.default()
    s0 = _free_state([0.05, -0.3, 0.2])
    mp = mass_properties(mass_p, s0.dps_propellant_kg, s0.aps_propellant_kg, s0.rcs_propellant_kg, 0.0)
    inertia = np.asarray(mp.inertia_kgm2)
    _, (q, w) = _propagate(s0, _NO_CONTROL, mass_p, prop_p, 0.0, 0.05, 6000)
    g = np.asarray(jax.vmap(frames.quat_to_dcm)(q))
    h_m = np.einsum("nji,jk,nk->ni", g, inertia, np.asarray(w))  # gᵀ I ω
    h0 = (np.asarray(frames.quat_to_dcm(s0.attitude_q)).T @ inertia @ np.asarray(s0.omega_body_radps))
    assert np.max(np.linalg.norm(h_m - h0, axis=-1)) / np.linalg.norm(h0) < 1e-9
    assert np.max(np.abs(np.linalg.norm(np.asarray(q), axis=-1) - 1.0)) <= 1e-12
    # kinetic energy too (torque-free)
    t = 0.5 * np.einsum("ni,ij,nj->n", np.asarray(w), inertia, np.asarray(w))
    assert np.max(np.abs(t / t[0] - 1.0)) < 1e-9


def test_axisymmetric_precession_rate_matches_closed_form():
    mass_p, prop_p = _axisymmetric_mass(), PropulsionParams.default()
    s0 = _free_state([0.4, 0.02, 0.0])
    mp = mass_properties(mass_p, s0.dps_propellant_kg, s0.aps_propellant_kg, s0.rcs_propellant_kg, 0.0)
    i = np.asarray(mp.inertia_kgm2)
    assert abs(i[1, 1] - i[2, 2]) < 1e-9 * i[1, 1] and np.max(np.abs(i - np.diag(np.diag(i)))) < 1e-9
    ixx, it = i[0, 0], i[1, 1]
    dt, n = 0.05, 2000
    _, (_, w) = _propagate(s0, _NO_CONTROL, mass_p, prop_p, 0.0, dt, n)
    w = np.asarray(w)
    angle = np.unwrap(np.arctan2(w[:, 2], w[:, 1]))
    rate = (angle[-1] - angle[0]) / ((n - 1) * dt)
    expected = (ixx - it) / it * 0.4     # body-frame precession of the transverse rate
    assert rate == pytest.approx(expected, rel=1e-8)
    assert np.allclose(w[:, 0], 0.4, atol=1e-12)


def test_constant_thrust_burn_follows_the_rocket_equation():
    mass_p, prop_p = _axisymmetric_mass(), PropulsionParams.default()
    s0 = replace(_free_state([0.0, 0.0, 0.0]), dps_propellant_kg=jnp.asarray(8000.0))
    mp = mass_properties(mass_p, s0.dps_propellant_kg, s0.aps_propellant_kg, s0.rcs_propellant_kg, 0.0)
    assert abs(float(mp.cg_m[1])) < 1e-12 and abs(float(mp.cg_m[2])) < 1e-12
    c = replace(_NO_CONTROL, dps_thrust_fraction=jnp.asarray(0.6))
    dt, n = 0.05, 8000   # 400 s at 60 %
    def body(st, _):
        return dynamics.rk4_step(st, c, mass_p, prop_p, spherical_gravity(0.0), dt), None
    s1, _ = jax.jit(lambda s: jax.lax.scan(body, s, None, length=n))(s0)
    m0 = float(mp.mass_kg)
    m1 = float(mass_properties(mass_p, s1.dps_propellant_kg, s1.aps_propellant_kg,
                               s1.rcs_propellant_kg, 0.0).mass_kg)
    expected_burned = 0.6 * float(prop_p.dps_rated_thrust_n) / float(prop_p.dps_exhaust_velocity_mps) * n * dt
    assert m0 - m1 == pytest.approx(expected_burned, rel=1e-9)
    dv = np.linalg.norm(np.asarray(s1.velocity_mps - s0.velocity_mps))
    assert dv == pytest.approx(float(prop_p.dps_exhaust_velocity_mps) * np.log(m0 / m1), rel=1e-6)


@pytest.mark.parametrize("request_s, expected_on_s", [(0.005, 0.014), (0.030, 0.030), (0.080, 0.080)])
def test_rcs_pulse_impulse_is_thrust_times_on_time(request_s, expected_on_s):
    built = scenario.build(scenario.load("coast"))
    p = replace(built.params, gravity=spherical_gravity(0.0))
    s = built.state
    jet = 0   # force +X
    u_first = replace(Inputs.none(), rcs_request_s=jnp.zeros(16).at[jet].set(request_s))
    stepper = jax.jit(step)
    s1 = stepper(p, s, u_first)
    for _ in range(4):
        s1 = stepper(p, s1, Inputs.none())
    mp0 = mass_properties(p.mass, s.lem.dps_propellant_kg, s.lem.aps_propellant_kg, s.lem.rcs_propellant_kg, 0.0)
    mp1 = mass_properties(p.mass, s1.lem.dps_propellant_kg, s1.lem.aps_propellant_kg, s1.lem.rcs_propellant_kg, 0.0)
    m_mean = 0.5 * float(mp0.mass_kg + mp1.mass_kg)
    impulse = np.linalg.norm(np.asarray(s1.lem.velocity_mps - s.lem.velocity_mps)) * m_mean
    thrust = float(p.propulsion.rcs_thrust_n)
    assert impulse == pytest.approx(thrust * expected_on_s, rel=1e-5)
    used = float(s.lem.rcs_propellant_kg - s1.lem.rcs_propellant_kg)
    assert used == pytest.approx(thrust * expected_on_s / float(p.propulsion.rcs_exhaust_velocity_mps), rel=1e-9)


def test_trim_command_points_the_thrust_through_the_cg():
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from lemsim.vehicle import propulsion as prop

    pp = PropulsionParams.default()

    @settings(max_examples=50, deadline=None)
    @given(st.floats(2.2, 5.0), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3))   # CG above the pivot
    def check(x, y, z):
        cg = jnp.array([x, y, z])
        u = np.asarray(prop.dps_thrust_direction(prop.dps_trim_command(pp, cg)))
        d = np.asarray(cg - pp.dps_pivot_m)
        assert np.linalg.norm(np.cross(u, d / np.linalg.norm(d))) < 1e-12 and np.dot(u, d) > 0

    check()


def test_held_forces_give_the_torque_about_a_cg():
    """The frame's engine forces are summed once about the body origin (``held_forces``) and
    the torque about a CG follows from them (``about_cg``): against the per-jet
    sum Σ (r_j − c) × F_j + (r_pivot − c) × F_dps written out here in numpy, for random duties,
    gimbal angles and CGs, and with a dry tank's engine switched off."""
    from lemsim.vehicle import propulsion as prop

    pp = PropulsionParams.default()
    rng = np.random.default_rng(7)
    pos, dirs = np.asarray(pp.rcs_jet_position_m), np.asarray(pp.rcs_jet_direction)
    for _ in range(20):
        duty = rng.uniform(0, 1, 16) * (rng.uniform(0, 1, 16) < 0.5)
        gimbal = rng.uniform(-0.1, 0.1, 2)
        thr, cg = rng.uniform(0.1, 0.93), rng.uniform(-0.3, 0.3, 3) + [3.0, 0.0, 0.0]
        dps_on, rcs_on = float(rng.uniform() < 0.8), float(rng.uniform() < 0.8)
        held = prop.held_forces(pp, thr, jnp.asarray(gimbal), 0.0, jnp.asarray(duty), 0.0)
        force, torque, dps_flow, _, rcs_flow = (np.asarray(x) for x in prop.about_cg(
            held, jnp.asarray(cg), dps_on, 1.0, rcs_on))
        dy, dz = gimbal
        u = np.array([np.cos(dy) * np.cos(dz), np.cos(dy) * np.sin(dz), -np.sin(dy)])
        f_dps = dps_on * thr * float(pp.dps_rated_thrust_n) * u
        f_jets = rcs_on * float(pp.rcs_thrust_n) * duty[:, None] * np.asarray(pp.rcs_jet_enabled)[:, None] * dirs
        want_f = f_dps + f_jets.sum(0)
        want_t = np.cross(np.asarray(pp.dps_pivot_m) - cg, f_dps) + np.cross(pos - cg, f_jets).sum(0)
        np.testing.assert_allclose(force, want_f, rtol=0, atol=1e-9 * np.abs(want_f).max())
        np.testing.assert_allclose(torque, want_t, rtol=0, atol=1e-9 * max(np.abs(want_t).max(), 1.0))
        assert float(dps_flow) == pytest.approx(dps_on * thr * float(pp.dps_rated_thrust_n)
                                                / float(pp.dps_exhaust_velocity_mps), rel=1e-14)
        assert float(rcs_flow) == pytest.approx(rcs_on * float(pp.rcs_thrust_n) * duty.sum()
                                                / float(pp.rcs_exhaust_velocity_mps), rel=1e-12)


def test_a_step_with_the_cg_and_inertia_held_stays_within_the_held_torques_bound():
    """``rk4_step`` holds the CG and inertia at the step's start (the module docstring's bound:
    the torque it misses is the thrust times the CG's move in half a frame). Against RK4 with
    every stage's own mass properties (written out here): 20 s of full throttle at the 6° gimbal
    limit with eight jets firing, down to 600 kg of DPS propellant (where the CG moves fastest),
    the body rate and attitude differ by less than that torque's effect over the burn,
    δω ≤ τ T / I and δθ ≤ τ T² / (2 I), and the position by less than the thrust turned by that
    angle, δr ≤ a τ T⁴ / (24 I); the propellant is the same."""
    from lemsim.vehicle import propulsion as prop

    mass_p, pp = MassParams.default(), PropulsionParams.default()
    s0 = dataclasses.replace(_free_state([0.01, -0.02, 0.005]), dps_propellant_kg=jnp.asarray(890.0))
    duty = jnp.asarray(np.r_[np.ones(8), np.zeros(8)] * 0.3)
    c = dataclasses.replace(_NO_CONTROL, dps_thrust_fraction=jnp.asarray(0.925),
                            dps_gimbal_rad=jnp.array([6.0, 0.0]) * np.pi / 180.0, rcs_duty=duty)
    grav = spherical_gravity()
    dt, n = 0.05, 400
    held = prop.held_forces(pp, c.dps_thrust_fraction, c.dps_gimbal_rad, c.aps_on, c.rcs_duty, c.staged)

    def own(st):
        mp = mass_properties(mass_p, st.dps_propellant_kg, st.aps_propellant_kg, st.rcs_propellant_kg, 0.0)
        return dynamics.derivatives(st, prop.about_point(held, mp.cg_m), 0.0, mass_p, grav, None, mp.inertia_kgm2)

    def reference(st, _):
        ax = lambda a, k, x: jax.tree_util.tree_map(lambda xi, ki: xi + a * ki, x, k)  # noqa: E731
        k1 = own(st)
        k2 = own(ax(0.5 * dt, k1, st))
        k3 = own(ax(0.5 * dt, k2, st))
        k4 = own(ax(dt, k3, st))
        new = jax.tree_util.tree_map(lambda x, a, b, cc, d: x + dt / 6.0 * (a + 2 * b + 2 * cc + d),
                                     st, k1, k2, k3, k4)
        return dataclasses.replace(new, attitude_q=frames.quat_normalize(new.attitude_q)), None

    def held_step(st, _):
        return dynamics.rk4_step(st, c, mass_p, pp, grav, dt), None

    run_n = jax.jit(lambda f, s: jax.lax.scan(f, s, None, length=n)[0], static_argnums=0)
    a, b = run_n(held_step, s0), run_n(reference, s0)
    assert float(a.dps_propellant_kg) < 600.0
    # the bound: thrust × (the CG's move in half a frame), with the CG's rate at the end of the burn
    mp_end = mass_properties(mass_p, a.dps_propellant_kg, a.aps_propellant_kg, a.rcs_propellant_kg, 0.0)
    flow = float(held.dps_flow)
    mp_next = mass_properties(mass_p, a.dps_propellant_kg - flow * dt, a.aps_propellant_kg,
                              a.rcs_propellant_kg, 0.0)
    move = float(jnp.linalg.norm(mp_next.cg_m - mp_end.cg_m))
    thrust = float(jnp.linalg.norm(held.force_dps)) + float(jnp.sum(jnp.linalg.norm(held.force_rcs)))
    tau = thrust * 0.5 * move
    i_min = float(jnp.min(jnp.linalg.eigvalsh(mp_end.inertia_kgm2)))
    t_burn = n * dt
    dw = float(jnp.linalg.norm(a.omega_body_radps - b.omega_body_radps))
    dq = float(jnp.linalg.norm(a.attitude_q - b.attitude_q))       # ≈ half the angle for small angles
    assert dw <= tau * t_burn / i_min, (dw, tau * t_burn / i_min)
    assert 2.0 * dq <= 0.5 * tau * t_burn ** 2 / i_min, (2 * dq, 0.5 * tau * t_burn ** 2 / i_min)
    # the thrust direction turned by that attitude difference, θ(t) ≤ τ t² / (2 I), integrated twice
    accel = thrust / float(mp_end.mass_kg)
    dr = float(jnp.linalg.norm(a.position_m - b.position_m))
    assert dr <= accel * tau * t_burn ** 4 / (24.0 * i_min), (dr, accel * tau * t_burn ** 4 / (24.0 * i_min))
    assert float(a.dps_propellant_kg) == pytest.approx(float(b.dps_propellant_kg), rel=1e-13)


def test_the_dps_gimbal_angles_are_right_hand_rotations_of_the_thrust_axis():
    """δ_y about body Y turns +X toward −Z, δ_z about Z toward +Y (the docstring had both signs
    reversed): the direction is R_z(δ_z) R_y(δ_y) x̂, written out in numpy."""
    from lemsim.vehicle.propulsion import dps_thrust_direction

    def r_y(a):
        return np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])

    def r_z(a):
        return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])

    for dy, dz in ((0.1, 0.0), (0.0, 0.1), (0.07, -0.05)):
        want = r_z(dz) @ r_y(dy) @ np.array([1.0, 0.0, 0.0])
        np.testing.assert_allclose(np.asarray(dps_thrust_direction(np.array([dy, dz]))), want, atol=1e-15)
    assert float(dps_thrust_direction(np.array([0.1, 0.0]))[2]) < 0.0
    assert float(dps_thrust_direction(np.array([0.0, 0.1]))[1]) > 0.0
