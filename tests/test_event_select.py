"""A sampled switch's time derivative (``numerics.event_select``) against the closed form of the
continuous-time switch it stands for.

A point moves at v1 until a check, once a cycle, finds it past x = 0; from then on at v2. In
continuous time the switch is at t* = −x0/v1 and x(T) = v2 (T − t*), so dx(T)/dx0 = v2/v1. The
sampled system switches at the first check after t*: a staircase in x0 whose pathwise derivative
is 1 and whose mean slope (over the check's phase) is v2/v1."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lemsim  # noqa: F401  (float64)
from lemsim.numerics import event_select

DT, N = 0.5, 40


def _fly(x0, v1, v2, select):
    def cycle(carry, _):
        x, on, m_prev = carry
        m = x                                    # the margin: past 0 switches to v2, for good
        new_on = on | (m > 0.0)
        v = select(new_on, new_on != on, v2, v1, m, m_prev)
        return (x + v * DT, new_on, m), None

    (x, _, _), _ = jax.lax.scan(cycle, (x0, jnp.asarray(False), x0), None, length=N)
    return x


def _where(on, flipped, a, b, m, m_prev):
    return jnp.where(on, a, b)


@pytest.mark.parametrize("v1, v2", [(2.0, 0.5), (1.0, 3.0), (0.7, -0.4)])
def test_the_switch_derivative_is_the_continuous_time_one_and_the_values_are_unchanged(v1, v2):
    x0s = jnp.linspace(-7.3, -2.1, 9)
    tangent = jax.vmap(lambda x0: jax.jvp(lambda a: _fly(a, v1, v2, event_select), (x0,), (1.0,))[1])(x0s)
    np.testing.assert_allclose(np.asarray(tangent), v2 / v1, rtol=1e-12)
    # the values are the plain selection's, bit for bit; its derivative is the pathwise 1
    assert np.array_equal(np.asarray(jax.vmap(lambda a: _fly(a, v1, v2, event_select))(x0s)),
                          np.asarray(jax.vmap(lambda a: _fly(a, v1, v2, _where))(x0s)))
    plain = jax.vmap(lambda x0: jax.jvp(lambda a: _fly(a, v1, v2, _where), (x0,), (1.0,))[1])(x0s)
    np.testing.assert_allclose(np.asarray(plain), 1.0, rtol=1e-12)
    # the staircase's mean slope over a span of many cycles is v2/v1 too (a second method)
    # (ten cycles' travel, off the check grid: each end is off by at most one jump |v1 − v2| Δt)
    lo = -11.877 * v1 * DT
    hi = lo + 10.0 * v1 * DT
    ends = jax.vmap(lambda a: _fly(a, v1, v2, _where))(jnp.array([lo, hi]))
    bound = 2.0 * abs(v2 - v1) * DT / (hi - lo)
    assert abs(float((ends[1] - ends[0]) / (hi - lo)) - v2 / v1) <= bound


def test_no_switch_derivative_without_a_sign_change_of_the_margin():
    """A selection that flips while its margin does not cross zero (both margins of one sign)
    gets only the selected branch's derivative."""
    val, tan = jax.jvp(lambda m: event_select(jnp.asarray(True), jnp.asarray(True), 3.0 * m, 1.0, m, 0.5),
                       (0.2,), (1.0,))
    assert float(val) == pytest.approx(0.6) and float(tan) == pytest.approx(3.0)
