"""Small numerical kernels written so that a ``vmap``ped batch rounds exactly like one run.

XLA may reorder a reduction or pick another LU kernel when an operation gains a batch axis;
the results then differ in the last bit, and a batch no longer equals its runs one by one.
These helpers use only elementwise operations in a fixed order.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def ordered_sum(x, axis: int = 0):
    """Sum along ``axis`` as a left-to-right chain of elementwise adds."""
    x = jnp.moveaxis(jnp.asarray(x), axis, 0)
    total = x[0]
    for i in range(1, x.shape[0]):
        total = total + x[i]
    return total


def solve3(m, b):
    """``m⁻¹ b`` for a 3×3 matrix by the adjugate (Cramer's rule), elementwise only."""
    a, bb, c = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    d, e, f = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    g, h, i = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    c00, c01, c02 = e * i - f * h, -(d * i - f * g), d * h - e * g
    c10, c11, c12 = -(bb * i - c * h), a * i - c * g, -(a * h - bb * g)
    c20, c21, c22 = bb * f - c * e, -(a * f - c * d), a * e - bb * d
    det = a * c00 + bb * c01 + c * c02
    x, y, z = b[..., 0], b[..., 1], b[..., 2]
    return jnp.stack([c00 * x + c10 * y + c20 * z,
                      c01 * x + c11 * y + c21 * z,
                      c02 * x + c12 * y + c22 * z], -1) / det[..., None]


def safe_norm(v):
    """|v| over the last axis, with derivative 0 (not NaN) at v = 0: under ``jvp`` the plain norm's
    derivative there is 0/0, which a run's tangents would then carry for the rest of the run (a
    norm of a force that is zero while the engines are off)."""
    n2 = jnp.sum(v * v, axis=-1)
    ok = n2 > 0.0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, n2, 1.0)), 0.0)


def dot3(a, b):
    """``a · b`` of 3-vectors, as a fixed chain of multiply-adds."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def matvec3(m, v):
    """``m @ v`` for a 3×3 matrix, elementwise only."""
    return jnp.stack([dot3(m[..., i, :], v) for i in range(3)], -1)


def matmul3(a, b):
    """``a @ b`` for 3×3 matrices, elementwise only."""
    bt = jnp.swapaxes(b, -1, -2)
    return jnp.stack([jnp.stack([dot3(a[..., i, :], bt[..., j, :]) for j in range(3)], -1)
                      for i in range(3)], -2)


# --- sensor quantisers with their mean slope as derivative ----------------------------------------
#
# A sensor's counts are floor/round of the sensed quantity; their derivative is 0 almost everywhere,
# so forward-mode sensitivities through the LGC (which sees only counts) would see nothing of the
# IMU's errors or the radars' biases. These give the values of jnp.floor / jnp.round exactly (the
# primal computation is unchanged, bit for bit) and take the quantiser's mean slope, 1, as the
# derivative ("straight through"): d counts = d x, the derivative of the counts' running mean. The
# remainder a counter carries (x − floor(x)) then has derivative 0, as it should: over many counts
# the sensed quantity is all in the counts.

def _straight_through(quantiser):
    """``quantiser`` (elementwise) with derivative 1: its values, the identity's tangent."""
    q = jax.custom_jvp(quantiser)
    q.defjvp(lambda primals, tangents: (quantiser(primals[0]), tangents[0]))
    return q


#: ``jnp.floor(x)`` with derivative 1 (the mean slope of the staircase)
quantise_floor = _straight_through(lambda x: jnp.floor(x))
#: ``jnp.round(x)`` (half to even) with derivative 1 (the mean slope of the staircase)
quantise_round = _straight_through(lambda x: jnp.round(x))


# --- switches with the derivative of their time --------------------------------------------------
#
# The LGC evaluates a switch condition once a cycle; a parameter that moves the condition moves the
# switch by whole cycles (a jump), and a pathwise derivative, holding the cycle fixed, sees none of
# it. The mean effect is the switch's time moving continuously: with the condition's margin m
# linear over the last cycle (m_prev → m_now, zero crossed at t*), a change δm moves t* by
# δt* = Δt δm / (m_prev − m_now), and the command held over the cycle after the switch is then, on
# average, the new one for Δt − δt* and the old one for δt*: δx = (x_new − x_old) δm / (m_now − m_prev)
# on top of the new command's own derivative (the saltation term of an event in a hybrid system).
#
# A margin moved in steps by data that arrive every N cycles (the landing radar's 8-s altitude
# updates in the seed's mixing, 4 LGC cycles) is not linear over the crossing cycle: most of the
# step m_prev → m_now is the update's, and the crossing's mean time moves with the margin's rate
# over the update period, not with the step. There the slope is the secant over the last N cycles,
# (m_now − m_{k−N}) / N per cycle (the same as the step for a margin linear in time).

def first_order_response(level, command, dt, tau):
    """A first-order lag of time constant ``tau`` driven by ``command`` held over a frame of ``dt``,
    exact over the frame: (the level at its end, its mean over the frame) from ``level`` at its
    start. After a step the mean lags the command by τ (1 − e^(−Δt/τ))/Δt of the gap: the impulse
    a cut-off from full leaves is τ."""
    decay = jnp.exp(-dt / tau)
    return command + (level - command) * decay, command + (level - command) * (1.0 - decay) * tau / dt


def event_select(on, flipped, x_on, x_off, margin_now, margin_prev, margin_window=None, window_cycles=1.0):
    """``jnp.where(on, x_on, x_off)`` in value (bit for bit), with the switch-time derivative:
    where ``flipped`` (the selection changed at this cycle) and the margin went from
    ``margin_prev`` to ``margin_now`` through zero (or from it), the tangent gains
    (x_new − x_old) δm / s, δm the tangent of ``margin_now`` and s the margin's slope per cycle:
    m_now − m_prev, or, given ``margin_window`` (the margin ``window_cycles`` cycles ago), the
    secant (m_now − m_window) / window_cycles where it has the step's sign. ``on``, ``flipped``:
    booleans."""
    if margin_window is None:
        margin_window = margin_prev
    return _event_select(on, flipped, x_on, x_off, margin_now, margin_prev, margin_window,
                         jnp.asarray(window_cycles, dtype=jnp.result_type(float)))


@jax.custom_jvp
def _event_select(on, flipped, x_on, x_off, margin_now, margin_prev, margin_window, window_cycles):
    return jnp.where(on, x_on, x_off)


@_event_select.defjvp
def _event_select_jvp(primals, tangents):
    on, flipped, x_on, x_off, m_now, m_prev, m_window, n = primals
    _, _, dx_on, dx_off, dm, _, _, _ = tangents
    value = jnp.where(on, x_on, x_off)
    crossed = flipped & (m_now * m_prev <= 0.0) & (m_now != m_prev)
    step = m_now - m_prev
    secant = (m_now - m_window) / n
    slope = jnp.where(secant * step > 0.0, secant, step)
    width = jnp.where(crossed, slope, 1.0)
    jump = jnp.where(on, x_on - x_off, x_off - x_on)             # x_new − x_old
    salt = jnp.where(crossed, dm / width, 0.0)
    return value, jnp.where(on, dx_on, dx_off) + jump * salt


@jax.custom_jvp
def value_with_derivative(value, model):
    """``value`` in value (bit for bit), with ``model``'s derivative: for a derivative model
    computed beside the values it stands for (same shape), e.g. a figure taken at a record that
    moves with an event on average (``analysis.sensitivity.figures``) or a thrust vector's switch
    time (``lgc.descent.ftp_thrust_vector``)."""
    del model
    return value


@value_with_derivative.defjvp
def _value_with_derivative_jvp(primals, tangents):
    return primals[0], tangents[1]
