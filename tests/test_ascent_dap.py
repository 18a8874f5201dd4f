"""The DAP flying the ascent stage (issue 11): RCS jets only, the ascent stage's mass properties,
and the APS offset torque fed forward (DAP-8, lgc/autopilot.py).

Oracle: the 6-DOF true motion (``vehicle.dynamics.rk4_step`` with the APS thrusting through its
fixed thrust point) flown here at 20 Hz with the DAP at 10 Hz, with and without the feed-forward;
the offset torque's closed form (r_APS − r_CG) × F x̂ computed here with NumPy from the mass
model's CG; the torque balance (over the burn the jets' mean torque cancels the APS torque).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lemsim  # noqa: F401  (float64)
from lemsim import frames
from lemsim.lgc import autopilot as A
from lemsim.pytree import replace
from lemsim.units import DEG
from lemsim.vehicle import dynamics
from lemsim.vehicle import mass as M
from lemsim.vehicle import propulsion as P
from lemsim.world.gravity import spherical_gravity
from lemsim.world.moon import MU_M3PS2, RADIUS_M

PP = P.PropulsionParams.default()
MASS = M.MassParams.default()
DT = 0.05
N_FRAMES = 600                         # 30 s of APS burn
LOADS = (0.0, 2_376.0, 287.0)          # staged: no DPS; APS and RCS propellant (kg)


#: initial attitudes off the command about Y (rad): the limit cycle's walk between the dead band's
#: edges is chaotic, a change of 10⁻¹² rad moves its mean error by tens of per cent
TILTS = (0.0, 1e-12, -1e-12, 3e-12, 1e-11, -1e-11, 3e-11, 1e-10)


def simulate(feedforward, tilt=0.0):
    dp = replace(A.DapParams.default(PP), aps_feedforward=feedforward)
    q0 = jnp.stack([jnp.cos(0.5 * tilt), 0.0 * tilt, jnp.sin(0.5 * tilt), 0.0 * tilt])
    s = dynamics.RigidState(jnp.array([RADIUS_M + 5_000.0, 0.0, 0.0]), jnp.array([0.0, 300.0, 0.0]),
                            q0, jnp.zeros(3), *map(jnp.asarray, LOADS))
    cmd = jnp.eye(3)
    ds = A.dap_initial(jnp.eye(3))

    def frame(carry, k):
        s, ds, left = carry
        mp = M.mass_properties(MASS, s.dps_propellant_kg, s.aps_propellant_kg, s.rcs_propellant_kg, 1.0)
        g = frames.quat_to_dcm(s.attitude_q)

        def dap(args):
            ds, _ = args
            ds, jets, _ = A.dap_update(dp, ds, cmd, g, s.omega_body_radps, mp.inertia_kgm2, mp.cg_m,
                                       aps_thrust_n=PP.aps_thrust_n)
            return ds, jets

        ds, left = jax.lax.cond(k % 2 == 0, dap, lambda a: a, (ds, left))
        on = jnp.minimum(left, DT)
        c = dynamics.Controls(jnp.asarray(0.0), jnp.zeros(2), jnp.asarray(1.0), on / DT, jnp.asarray(1.0))
        _, tau_aps, _, _, _ = P.forces_and_torques(PP, mp.cg_m, 0.0, jnp.zeros(2), 1.0, jnp.zeros(16), 1.0)
        _, tau_jets, _, _, _ = P.forces_and_torques(PP, mp.cg_m, 0.0, jnp.zeros(2), 0.0, on / DT, 1.0)
        s = dynamics.rk4_step(s, c, MASS, PP, spherical_gravity(MU_M3PS2), DT)
        e = A.attitude_error(cmd, frames.quat_to_dcm(s.attitude_q))
        return (s, ds, left - on), (e, tau_aps, tau_jets, ds.feedforward_nm, mp.cg_m)

    _, out = jax.lax.scan(frame, (s, ds, jnp.zeros(16)), jnp.arange(N_FRAMES))
    return out


@pytest.fixture(scope="module")
def runs():
    """[with, without the feed-forward] at each of ``TILTS``: runs[0], runs[1] start on the command."""
    ff = jnp.array([1.0, 0.0] * len(TILTS))
    tilt = jnp.repeat(jnp.asarray(TILTS), 2)
    out = jax.jit(jax.vmap(simulate))(ff, tilt)
    return [tuple(np.asarray(o[i]) for o in out) for i in range(2 * len(TILTS))]


def test_feedforward_torque_is_the_offset_torque_closed_form(runs):
    """DAP-8 predicts (r_APS − r_CG) × F x̂ (NumPy, from the mass model's CG); it is about Y (the
    ascent stage's CG is off the thrust line in Z) and equals the APS torque the truth applies."""
    e, tau_aps, _, ff, cg = runs[0]
    f = float(PP.aps_thrust_n)
    arm = np.asarray(PP.aps_position_m)[None, :] - cg
    closed = np.cross(arm, np.array([f, 0.0, 0.0]))
    assert np.allclose(ff[::2], closed[::2], atol=1e-9)          # the DAP cycles (every 2nd frame)
    assert np.allclose(tau_aps, closed, atol=1e-9)
    assert abs(closed[0, 1]) > 300.0 and abs(closed[0, 0]) < 1e-9 and abs(closed[0, 2]) < 1e-6 * abs(closed[0, 1])


def test_feedforward_lowers_the_attitude_error_of_the_aps_burn(runs):
    """Without the feed-forward the steady APS torque holds the attitude at the dead band's edge
    (the phase plane only answers the rate it has built); with it the jets cancel the torque as it
    acts and the mean error about the offset axis is at least 15 % lower, the largest no larger.
    In both the jets' mean torque cancels the APS's (the torque balance, 5 %). What is left with
    the feed-forward is the minimum impulse (14 ms): the U and V pairs that cancel a Y torque of
    ≈ 405 N m need ≈ 13.6 ms each per 0.1-s cycle, so the pulse over-compensates by a few per cent
    and the attitude walks slowly to the other edge — when, is chaotic (``TILTS``: 10⁻¹² rad moves
    one run's ratio of mean errors between 0.53 and 0.87), so the mean is the ensemble's; the
    largest error is lower in every run."""
    db = float(A.DapParams.default(PP).deadband_rad)
    e_ff, tau_aps, jets_ff, _, _ = runs[0]
    e_no, _, jets_no, _, _ = runs[1]
    settle = 40                                                # 2 s
    y_ff, y_no = np.abs(e_ff[settle:, 1]), np.abs(e_no[settle:, 1])
    assert np.mean(y_no) > 1.2 * db                            # without: held past the edge
    y_ens = np.array([[np.mean(np.abs(runs[2 * k + j][0][settle:, 1])) for j in (0, 1)] for k in range(len(TILTS))])
    assert np.mean(y_ens[:, 0]) < 0.85 * np.mean(y_ens[:, 1]), y_ens / DEG
    for k in range(len(TILTS)):
        big_ff, big_no = (np.max(np.abs(runs[2 * k + j][0][settle:, 1])) for j in (0, 1))
        assert big_ff <= big_no, (TILTS[k], big_ff / DEG, big_no / DEG)
    for jets in (jets_ff, jets_no):
        assert np.mean(jets[settle:, 1]) == pytest.approx(-np.mean(tau_aps[settle:, 1]), rel=0.05)
    assert np.max(np.abs(e_ff[settle:, [0, 2]])) <= db          # the other axes stay put


def test_the_lgcs_aps_thrust_model_is_a_first_order_response_with_the_pads_tail_off():
    """DAP-8's assumed APS thrust (``lgc.computer.aps_thrust_model``): the LGC's own command
    through a first-order response whose time constant is the pad's tail-off impulse over the
    thrust. Closed forms: a step on from rest averages 1 − (τ/Δt)(1 − e^(−Δt/τ)) over its first
    frame and reaches 1 − e^(−t/τ); after an off command from full thrust the frame means sum to
    τ, the impulse (over F) that N-47/N-51's cut-off compensation assumes; τ is the engine's own
    (``propulsion.aps_response_s``) with the default pad."""
    from lemsim.lgc.computer import LgcParams, aps_thrust_model

    lp = LgcParams.default()
    tau = float(lp.ascent.aps_tail_off_impulse_ns) / float(lp.ascent.aps_thrust_n)
    assert tau == pytest.approx(float(PP.aps_response_s), rel=1e-12)
    level, mean = aps_thrust_model(lp, jnp.asarray(0.0), jnp.asarray(1.0), DT)
    assert float(mean) == pytest.approx(1.0 - tau / DT * (1.0 - np.exp(-DT / tau)), rel=1e-12)
    for _ in range(9):
        level, _ = aps_thrust_model(lp, level, jnp.asarray(1.0), DT)
    assert float(level) == pytest.approx(1.0 - np.exp(-10 * DT / tau), rel=1e-12)
    level, impulse = jnp.asarray(1.0), 0.0
    for _ in range(400):
        level, mean = aps_thrust_model(lp, level, jnp.asarray(0.0), DT)
        impulse += float(mean) * DT
    assert impulse == pytest.approx(tau, rel=1e-9)
