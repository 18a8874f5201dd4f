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


N_HELD = 120


def _fly_held(x0, v1, v2, every, window):
    """As :func:`_fly`, but the check sees the margin only as of its last update, every ``every``
    cycles (a reading held between updates); the selection is given the margin ``window`` cycles
    ago for its slope."""
    def cycle(carry, k):
        x, on, m_held, past = carry
        m = jnp.where(k % every == 0, x, m_held)
        new_on = on | (m > 0.0)
        v = event_select(new_on, new_on != on, v2, v1, m, past[-1], past[-window], window)
        return (x + v * DT, new_on, m, jnp.concatenate([past[1:], m[None]])), None

    start = (x0, jnp.asarray(False), x0, jnp.full(every, x0))
    (x, _, _, _), _ = jax.lax.scan(cycle, start, jnp.arange(N_HELD))
    return x


@pytest.mark.parametrize("v1, v2", [(2.0, 0.5), (1.0, 3.0)])
def test_a_margin_updated_every_n_cycles_takes_its_slope_over_the_update_period(v1, v2):
    """Updated every 4 cycles, the margin steps by 4 cycles' travel at the crossing: the one-cycle
    slope gives only a quarter of the switch's time derivative, 1 + (v2/v1 − 1)/4; the secant over
    the update period gives the continuous-time v2/v1, and so does the staircase's mean slope."""
    every = 4
    x0s = jnp.linspace(-7.3, -2.1, 9)
    windowed = jax.vmap(lambda a: jax.jvp(lambda b: _fly_held(b, v1, v2, every, every), (a,), (1.0,))[1])(x0s)
    np.testing.assert_allclose(np.asarray(windowed), v2 / v1, rtol=1e-12)
    one = jax.vmap(lambda a: jax.jvp(lambda b: _fly_held(b, v1, v2, every, 1), (a,), (1.0,))[1])(x0s)
    np.testing.assert_allclose(np.asarray(one), 1.0 + (v2 / v1 - 1.0) / every, rtol=1e-12)
    # the mean slope of the values over twenty update periods (each end off by one update's jump)
    lo = -97.3 * v1 * DT
    hi = lo + 20.0 * every * v1 * DT
    ends = jax.vmap(lambda a: _fly_held(a, v1, v2, every, every))(jnp.array([lo, hi]))
    bound = 2.0 * abs(v2 - v1) * every * DT / (hi - lo)
    assert abs(float((ends[1] - ends[0]) / (hi - lo)) - v2 / v1) <= bound


def test_a_switch_to_a_command_over_the_engines_stop_keeps_its_time_derivative():
    """The LGC's full-throttle command (93.04 %) lies over the DPS's stop (93 %): the engine flies
    the stop. A point moving at the band's 0.5 until the check finds it past 0, then at the limited
    FTP command, has in continuous time dx(T)/dx0 = v_stop / v1; dx(T)/d(stop) is the time flown
    at the stop. A clip's zero slope would cut the switch's saltation (dx/dx0 = 1, the pathwise
    value)."""
    from types import SimpleNamespace

    from lemsim.vehicle.propulsion import dps_throttle_limit

    v1, v_cmd = 0.5, 0.930381

    def fly(x0, stop):
        eng = SimpleNamespace(dps_min_throttle=0.1, dps_ftp=stop)
        def select(on, fl, a, b, m, mp):
            return dps_throttle_limit(eng, event_select(on, fl, a, b, m, mp))

        return _fly(x0, v1, v_cmd, select)

    x0s = jnp.linspace(-7.3, -2.1, 9)
    d_x0 = jax.vmap(lambda a: jax.jvp(lambda b: fly(b, 0.93), (a,), (1.0,))[1])(x0s)
    # the saltation carries the command's jump (0.930381 − 0.5) where the engine's is (0.93 − 0.5)
    np.testing.assert_allclose(np.asarray(d_x0), 0.93 / v1, rtol=1e-3)
    d_stop = jax.vmap(lambda a: jax.jvp(lambda s: fly(a, s), (0.93,), (1.0,))[1])(x0s)
    # the stop's own derivative is pathwise: the cycles flown at it, from the first check past 0
    k_switch = np.floor(-np.asarray(x0s) / (v1 * DT)) + 1.0
    np.testing.assert_allclose(np.asarray(d_stop), (N - k_switch) * DT, rtol=1e-12)
