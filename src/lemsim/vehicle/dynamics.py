"""6-DOF true motion of the LEM in the M-frame (stands in for the seed's sheets A, C and D).

Translational motion (sheet A stand-in): the CG moves under the true lunar gravity and the
non-gravitational force of the engines,

    r̈ = g(r, t) + g_ijᵀ F_B / m                                       (M-frame)

with g the point mass −μ r/|r|³ plus, unless switched off, the Moon's degree-2 field (J2, C22)
turning with the Moon (:mod:`lemsim.world.gravity`, GR-1…GR-3), evaluated at each RK4
sub-step's position and time.

Rotational motion (sheet C stand-in, Euler's equations, the seed's references 23–28):

    I ω̇ = τ_B − ω × (I ω)            ω = p î_B + q ĵ_B + r k̂_B         (C-11)

with attitude as a quaternion (``frames.quat_derivative``), renormalised after each step, from
which the body-from-M matrix g_ij (D-40) follows. The slowly varying CG and inertia are held at
their values at the start of the step (the İω term of a variable-mass body is neglected; it is
below 1e-4 of the torques here): at the DPS's full throttle (14.6 kg/s) the CG moves 0.03–0.14 mm
a 50-ms frame, almost all along the thrust axis (0.0005–0.002 mm across it), and the inertia by
4–12 · 10⁻⁵ of itself. The torque the held CG misses, over a step on average, is at most
0.04 N m for the DPS at zero gimbal angle (0.3 N m at its 6° limit) and 0.03 N m per jet, against
the hundreds of N m of a centimetre's CG offset under the DPS. Propellant masses are integrated
with the state and each stage takes its own mass, so thrust/mass is exact to the integrator's
order over a burn.

One RK4 step per base frame; forces are held over the frame (zero-order hold of the
controls, as the simulator's frame-synchronous computer did): the engines' body-axis forces and
their moments about the frame's CG are formed once a frame (``propulsion.held_forces``,
``propulsion.about_point``), and each stage sums them with its propellant-left switches
(``propulsion.engine_sums``).
"""

from __future__ import annotations

import jax.numpy as jnp

from lemsim.frames import dcm_to_quat, quat_derivative, quat_normalize, quat_to_dcm
from lemsim.numerics import matvec3, solve3
from lemsim.pytree import pytree_dataclass
from lemsim.vehicle import mass as mass_model
from lemsim.vehicle import propulsion as prop
from lemsim.world.gravity import GravityParams, gravity_m
from lemsim.world.moon import MoonRotation, s_from_m_at

Array = jnp.ndarray


@pytree_dataclass
class RigidState:
    """The integrated part of the LEM's true state (M-frame, SI)."""

    position_m: Array          # CG position, M-frame
    velocity_mps: Array        # CG velocity, M-frame (inertial)
    attitude_q: Array          # body_from_m quaternion (scalar first)
    omega_body_radps: Array    # p, q, r
    dps_propellant_kg: Array
    aps_propellant_kg: Array
    rcs_propellant_kg: Array


@pytree_dataclass
class Controls:
    """Actuator state held over one frame."""

    dps_thrust_fraction: Array  # actual throttle × engine on
    dps_gimbal_rad: Array       # (2,)
    aps_on: Array
    rcs_duty: Array             # (16,) fraction of the frame each jet fires
    staged: Array


def at_rest_on_the_moon(position_s_m, body_from_s, s_from_m, omega_m_radps):
    """A body at rest in the Moon-fixed frame (S axes): its position, velocity, attitude
    quaternion and body rate in the M frame, from its fixed position ``position_s_m`` and
    attitude ``body_from_s``, with ``s_from_m`` the Moon's orientation now and ``omega_m_radps``
    its rotation (M axes). The landed LEM (``sim/step.py``) and the surface-stay skip
    (``sim/mission.py``) both hold it so."""
    pos = s_from_m.T @ position_s_m
    g = body_from_s @ s_from_m
    return pos, jnp.cross(omega_m_radps, pos), dcm_to_quat(g), g @ omega_m_radps


def derivatives(s: RigidState, loads: prop.HeldForces, staged, mass_p, gravity: GravityParams, s_from_m,
                inertia_kgm2):
    """Time derivative of the rigid state, with the frame's held engine forces ``loads``, their
    moments about the frame's CG (``propulsion.about_point`` of ``propulsion.held_forces``; an
    engine whose tank is dry gives none), the inertia about that CG (both the frame's start,
    held over the step) and the Moon's orientation ``s_from_m`` at this instant (None: a Moon
    fixed in M); the mass is this state's own. ``mass_p`` is the mass model's parts or their
    ``mass.MassTable``."""
    mass = mass_model.total_mass(mass_p, s.dps_propellant_kg, s.aps_propellant_kg, s.rcs_propellant_kg, staged)
    have_dps = (s.dps_propellant_kg > 0.0).astype(jnp.float64)
    have_aps = (s.aps_propellant_kg > 0.0).astype(jnp.float64)
    have_rcs = (s.rcs_propellant_kg > 0.0).astype(jnp.float64)
    force_b, torque_b, dps_flow, aps_flow, rcs_flow = prop.engine_sums(loads, have_dps, have_aps, have_rcs)
    g = quat_to_dcm(s.attitude_q)
    accel = gravity_m(gravity, s.position_m, s_from_m) + matvec3(g.T, force_b) / mass
    w = s.omega_body_radps
    iw = matvec3(inertia_kgm2, w)
    wdot = solve3(inertia_kgm2, torque_b - jnp.cross(w, iw))
    return RigidState(
        position_m=s.velocity_mps,
        velocity_mps=accel,
        attitude_q=quat_derivative(s.attitude_q, w),
        omega_body_radps=wdot,
        dps_propellant_kg=-dps_flow,
        aps_propellant_kg=-aps_flow,
        rcs_propellant_kg=-rcs_flow,
    )


def _axpy(a, x: RigidState, y: RigidState) -> RigidState:
    return RigidState(*[yi + a * xi for xi, yi in zip(_leaves(x), _leaves(y))])


def _leaves(s: RigidState):
    return (s.position_m, s.velocity_mps, s.attitude_q, s.omega_body_radps,
            s.dps_propellant_kg, s.aps_propellant_kg, s.rcs_propellant_kg)


def rk4_step(s: RigidState, c: Controls, mass_p, prop_p, gravity: GravityParams, dt,
             moon: MoonRotation | None = None, t_s=0.0, held: prop.HeldForces | None = None,
             frame_mass: mass_model.MassProperties | None = None) -> RigidState:
    """One classical Runge–Kutta step from time ``t_s`` (the gravity field turns with ``moon``;
    None: a Moon fixed in M); the quaternion is renormalised afterwards. ``held``: the frame's
    ``propulsion.held_forces`` of ``c``, and ``frame_mass``: the mass properties of ``s``, when
    the caller has them already. The CG and inertia are the step's start values (module
    docstring); the mass, the propellant flows and gravity are each stage's own."""
    if moon is None:
        a0 = a_half = a1 = None
    else:                                   # the Moon's orientation at the three RK4 times
        a0, a_half, a1 = (s_from_m_at(moon, t) for t in (t_s, t_s + 0.5 * dt, t_s + dt))
    if held is None:
        held = prop.held_forces(prop_p, c.dps_thrust_fraction, c.dps_gimbal_rad, c.aps_on, c.rcs_duty, c.staged)
    if frame_mass is None:
        frame_mass = mass_model.mass_properties(mass_p, s.dps_propellant_kg, s.aps_propellant_kg,
                                                s.rcs_propellant_kg, c.staged)
    loads = prop.about_point(held, frame_mass.cg_m)
    f = lambda st, a: derivatives(st, loads, c.staged, mass_p, gravity, a, frame_mass.inertia_kgm2)  # noqa: E731
    k1 = f(s, a0)
    k2 = f(_axpy(0.5 * dt, k1, s), a_half)
    k3 = f(_axpy(0.5 * dt, k2, s), a_half)
    k4 = f(_axpy(dt, k3, s), a1)
    out = [x + dt / 6.0 * (a + 2.0 * b + 2.0 * cc + d)
           for x, a, b, cc, d in zip(_leaves(s), _leaves(k1), _leaves(k2), _leaves(k3), _leaves(k4))]
    new = RigidState(*out)
    return RigidState(
        position_m=new.position_m,
        velocity_mps=new.velocity_mps,
        attitude_q=quat_normalize(new.attitude_q),
        omega_body_radps=new.omega_body_radps,
        dps_propellant_kg=jnp.maximum(new.dps_propellant_kg, 0.0),
        aps_propellant_kg=jnp.maximum(new.aps_propellant_kg, 0.0),
        rcs_propellant_kg=jnp.maximum(new.rcs_propellant_kg, 0.0),
    )
