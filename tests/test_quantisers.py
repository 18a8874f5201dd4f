"""Sensor quantisers and their derivatives (``numerics.quantise_floor`` / ``quantise_round``).

The LGC sees only counts (CDU, PIPA, the radars' readings). A floor or round has derivative 0, so
before these quantisers a forward-mode sensitivity through the closed loop saw nothing of the IMU's
errors: d(every figure)/d(gyro drift) was exactly 0. The quantisers keep the values of jnp.floor /
jnp.round bit for bit and take the staircase's mean slope, 1, as derivative. Checked here against
what that slope means, independently of the rule: the counts' derivative equals the derivative of
the continuous quantity they count (the sensed velocity over the pulse size, the angle over the
LSB), and the remainder a counter carries has derivative 0.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import lemsim  # noqa: F401
from lemsim.numerics import quantise_floor, quantise_round
from lemsim.pgns import accelerometer as A
from lemsim.pgns import cdu as C
from lemsim.pytree import replace


def test_values_are_floor_and_round_exactly():
    x = jnp.asarray(np.random.default_rng(1).uniform(-1e4, 1e4, 4001).tolist() + [0.5, 1.5, 2.5, -0.5, -2.0])
    np.testing.assert_array_equal(np.asarray(quantise_floor(x)), np.floor(np.asarray(x)))
    np.testing.assert_array_equal(np.asarray(quantise_round(x)), np.round(np.asarray(x)))   # half to even
    assert float(jax.grad(lambda v: jnp.floor(v))(2.3)) == 0.0             # what jnp gives
    assert float(jax.grad(quantise_floor)(2.3)) == 1.0 and float(jax.grad(quantise_round)(2.3)) == 1.0


def test_cdu_counts_follow_the_angle_at_one_count_per_lsb():
    a = jnp.array([0.1, 1.2, 4.0])
    counts, dcounts = jax.jvp(C.angle_to_counts, (a,), (jnp.ones(3),))
    np.testing.assert_allclose(np.asarray(dcounts), 1.0 / C.CDU_LSB_RAD, rtol=1e-15)
    # the LGC's angle from the counts then has derivative 1: it follows the gimbal angle
    _, dang = jax.jvp(lambda x: C.counts_to_angle(C.angle_to_counts(x)), (a,), (jnp.ones(3),))
    np.testing.assert_allclose(np.asarray(dang), 1.0, rtol=1e-12)


def test_pipa_counts_carry_the_velocitys_derivative_and_the_remainder_none():
    """Over 2,000 frames of a varying acceleration scaled by k, the PIPA counts' tangent times the
    pulse size equals the tangent of the integrated velocity (∝ k, computed in closed form), and the
    remainder's tangent is 0."""
    ap = A.AccelParams.default()
    dt, n = 0.05, 2000
    t = dt * np.arange(n + 1)
    shape = np.stack([np.sin(0.3 * t) + 1.2, 0.4 * np.cos(0.7 * t), -0.9 + 0.0 * t], -1)   # m/s² per unit k
    s0 = A.PipaState(accel_output_prev_mps2=jnp.asarray(shape[0]), velocity_mps=jnp.zeros(3),
                     counts=jnp.zeros(3), remainder_mps=jnp.zeros(3), cycle_dv_mps=jnp.zeros(3),
                     cycle_time_s=jnp.asarray(0.0), limit_flags=jnp.zeros(3))
    ap = replace(ap, k_upper_mps=jnp.asarray(1e9), k_lower_mps=jnp.asarray(-1e9))

    def run(k):
        s = replace(s0, accel_output_prev_mps2=k * jnp.asarray(shape[0]))

        def body(s, a):
            return A.pipa_step(ap, s, k * a, jnp.zeros(3), dt, jnp.asarray(0.0)), None
        s, _ = jax.lax.scan(body, s, jnp.asarray(shape[1:]))
        return s.counts, s.remainder_mps, s.velocity_mps

    (counts, rem, vel), (dc, drem, dvel) = jax.jvp(run, (jnp.asarray(3.0),), (jnp.asarray(1.0),))
    trap = 0.5 * (shape[1:] + shape[:-1]).sum(0) * dt          # ∫ shape dt by the PIPA's trapezoid
    np.testing.assert_allclose(np.asarray(vel), 3.0 * trap, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(dvel), trap, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(dc) * ap.pulse_mps, trap, rtol=1e-12)
    np.testing.assert_array_equal(np.asarray(drem), 0.0)
    np.testing.assert_allclose(np.asarray(counts) * ap.pulse_mps + np.asarray(rem), np.asarray(vel), atol=1e-9)
