"""members.any_member: a rare branch stays a real branch in a vmapped batch, and every member
gets the value it gets alone."""

import numpy as np

import lemsim  # noqa: F401  (float64)
import jax
import jax.numpy as jnp

from lemsim.members import any_member, members_axis


def _member(x):
    need = x > 2.0

    def rare(v):
        return jnp.where(need, jnp.sin(v) * jnp.exp(v), v)

    return jax.lax.cond(any_member(need), rare, lambda v: v, x)


def _batch(xs):
    with members_axis("members") as name:
        return jax.vmap(_member, axis_name=name)(xs)


def test_a_batch_equals_its_members_alone_and_keeps_the_branch():
    xs = jnp.array([0.5, 1.0, 2.5, -3.0, 7.0])
    alone = np.array([float(jax.jit(_member)(x)) for x in xs])
    np.testing.assert_array_equal(np.asarray(jax.jit(_batch)(xs)), alone)
    assert np.array_equal(alone, np.where(np.asarray(xs) > 2.0, np.sin(xs) * np.exp(xs), xs))
    # no member needs it: the batch skips it (the branch taken is the identity)
    np.testing.assert_array_equal(np.asarray(jax.jit(_batch)(xs[:2])), np.asarray(xs[:2]))
    # the batch's jaxpr keeps a cond with an unbatched predicate, not a select of both branches
    text = str(jax.make_jaxpr(_batch)(xs))
    assert "cond[" in text and "select_n" not in text.split("cond[")[0]
    plain = str(jax.make_jaxpr(jax.vmap(_member))(xs))      # without the axis: a select
    assert "cond[" not in plain and "select_n" in plain
