"""The members axis of a vmapped batch, for work that only some members need now and then.

Under ``vmap`` a ``lax.cond`` whose predicate differs between members becomes a select: both
branches run for every member in every frame. Where a branch is rare (the descent guidance's
initialisation at PDI and throttle-up, once or twice a run) and its result is only selected where
the predicate holds, :func:`any_member` makes the predicate the batch's: the branch runs, as a
real branch, only in the frames where some member needs it, and each member still takes its own
result by ``jnp.where``. Outside a batch it is the predicate itself, so a single run and each
member of a batch compute the same values bit for bit.

``sim.run``'s batch chunk traces inside :func:`members_axis`; its loops run over the whole batch
and only the per-member work (a frame, a record's telemetry) is vmapped (:func:`per_member`, the
same axis name), so ``vmap`` batches each function once instead of through the loops' batching
rules.
"""

from __future__ import annotations

import contextlib
import contextvars

import jax
import jax.numpy as jnp

_AXIS: contextvars.ContextVar = contextvars.ContextVar("lemsim_members_axis", default=None)


@contextlib.contextmanager
def members_axis(name: str = "members"):
    """Trace the enclosed ``vmap(..., axis_name=name)`` as a batch of members."""
    token = _AXIS.set(name)
    try:
        yield name
    finally:
        _AXIS.reset(token)


def any_member(pred):
    """``pred`` (a boolean scalar) where no batch is being traced; in a batch, whether it holds
    for any member (the same, unbatched value for all)."""
    name = _AXIS.get()
    if name is None:                            # static: traced outside a batch
        return pred
    return jax.lax.psum(jnp.asarray(pred).astype(jnp.int32), name) > 0


def per_member(fn, in_axes, out_axes):
    """``fn`` vmapped over the members of the batch being traced (:func:`members_axis`: its name
    is ``vmap``'s ``axis_name``, so :func:`any_member` inside ``fn`` reduces over the batch)."""
    return jax.vmap(fn, in_axes=in_axes, out_axes=out_axes, axis_name=_AXIS.get())


def member_where(c, a, b):
    """Leaf-wise ``where`` over two pytrees of batched leaves, ``c`` one flag per member (the
    leading axis of every leaf): member ``i`` of ``a`` where ``c[i]``, else of ``b``."""
    return jax.tree_util.tree_map(
        lambda x, y: jnp.where(jnp.reshape(c, jnp.shape(c) + (1,) * (jnp.ndim(x) - jnp.ndim(c))), x, y), a, b)
