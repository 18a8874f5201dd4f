"""The members axis of a vmapped batch, for work that only some members need now and then.

Under ``vmap`` a ``lax.cond`` whose predicate differs between members becomes a select: both
branches run for every member in every frame. Where a branch is rare (the descent guidance's
initialisation at PDI and throttle-up, once or twice a run) and its result is only selected where
the predicate holds, :func:`any_member` makes the predicate the batch's: the branch runs, as a
real branch, only in the frames where some member needs it, and each member still takes its own
result by ``jnp.where``. Outside a batch it is the predicate itself, so a single run and each
member of a batch compute the same values bit for bit.

``sim.run``'s batch chunk traces the step inside :func:`members_axis` with the same name given
to ``vmap``'s ``axis_name``.
"""

from __future__ import annotations

import contextlib
import contextvars

import jax
import jax.numpy as jnp

_AXIS: contextvars.ContextVar = contextvars.ContextVar("lemsim_members_axis", default=None)


@contextlib.contextmanager
def members_axis(name: str):
    """Trace the enclosed ``vmap(..., axis_name=name)`` as a batch of members."""
    token = _AXIS.set(name)
    try:
        yield name
    finally:
        _AXIS.reset(token)


def in_batch() -> bool:
    """Whether a batch is being traced (static)."""
    return _AXIS.get() is not None


def any_member(pred):
    """``pred`` (a boolean scalar) where no batch is being traced; in a batch, whether it holds
    for any member (the same, unbatched value for all)."""
    name = _AXIS.get()
    if name is None:                            # static: traced outside a batch
        return pred
    return jax.lax.psum(jnp.asarray(pred).astype(jnp.int32), name) > 0
