"""The one way lemsim declares a pytree: a frozen dataclass registered with JAX.

Fields are data leaves (arrays) unless declared with ``static_field()``; static fields are
part of the tree structure (shapes, the choice of a built-in model) and recompile when changed.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import jax

T = TypeVar("T")


def pytree_dataclass(cls: type[T]) -> type[T]:
    """Make ``cls`` a frozen dataclass and register it as a JAX pytree node."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    data, meta = [], []
    for f in dataclasses.fields(cls):
        (meta if f.metadata.get("static", False) else data).append(f.name)
    return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)


def static_field(**kwargs: Any) -> Any:
    """A dataclass field that is tree structure, not a leaf."""
    return dataclasses.field(metadata={"static": True}, **kwargs)


def replace(obj: T, **changes: Any) -> T:
    """``dataclasses.replace`` for lemsim pytrees (an instructor malfunction is one of these)."""
    return dataclasses.replace(obj, **changes)


class NotAValue(KeyError):
    """A path that names a group of parameters, a part the object does not have, or structure:
    nothing ``replace_path`` can set."""


def replace_path(obj: T, path: str, value: Any) -> T:
    """``obj`` with the array leaf at the dotted ``path`` replaced (``"gyro.fixed_drift_meru"``).

    The one way a scenario file, a dispersion or the instructor station sets a parameter: the
    path must name an existing field and the value must keep the leaf's shape (float64, never
    weakly typed, so nothing recompiles).
    """
    import jax.numpy as jnp

    head, _, rest = path.partition(".")
    if not dataclasses.is_dataclass(obj):
        raise KeyError(f"path {path!r} goes through a leaf (an array has no fields)")
    names = {f.name for f in dataclasses.fields(obj)}
    if head not in names:
        raise KeyError(f"{type(obj).__name__} has no field {head!r} (path {path!r}); "
                       f"fields: {sorted(names)}")
    old = getattr(obj, head)
    if rest:
        if old is None:
            raise NotAValue(f"path {path!r}: {head!r} is not part of this scenario")
        return dataclasses.replace(obj, **{head: replace_path(old, rest, value)})
    if old is None:
        raise NotAValue(f"{head!r} is not part of this scenario (path {path!r})")
    if dataclasses.is_dataclass(old):
        raise NotAValue(f"{head!r} is a group of parameters, not a value (path {path!r}); its fields: "
                        f"{sorted(f.name for f in dataclasses.fields(old))}")
    if next(f for f in dataclasses.fields(obj) if f.name == head).metadata.get("static", False):
        raise NotAValue(f"{head!r} is structure, not a value (path {path!r})")
    new = jnp.asarray(value, jnp.float64)
    if jnp.shape(new) != jnp.shape(old):
        raise ValueError(f"{path}: expected shape {jnp.shape(old)}, got {jnp.shape(new)}")
    return dataclasses.replace(obj, **{head: new})


def leaf_paths(obj: Any, prefix: str = "") -> list[str]:
    """Dotted paths of every data leaf of a pytree dataclass, in field order (what
    ``replace_path`` accepts)."""
    out: list[str] = []
    for f in dataclasses.fields(obj):
        if f.metadata.get("static", False):
            continue
        v = getattr(obj, f.name)
        if v is None:                        # an optional part not loaded: no leaves
            continue
        if dataclasses.is_dataclass(v):
            out.extend(leaf_paths(v, f"{prefix}{f.name}."))
        else:
            out.append(f"{prefix}{f.name}")
    return out


def tree_where(cond, a, b):
    """Leaf-wise ``jnp.where(cond, a, b)`` over two pytrees of the same structure."""
    import jax.numpy as jnp

    return jax.tree_util.tree_map(lambda x, y: jnp.where(cond, x, y), a, b)


def dotted(keypath) -> str:
    """A ``jax.tree_util`` key path spelt as ``replace_path`` spells it (``"imu.gyro.bias"``; a
    sequence index as its number: ``"sensors.lr_beams.0"``)."""
    return ".".join(str(getattr(k, "name", getattr(k, "key", getattr(k, "idx", k)))) for k in keypath)


def strong_types(tree: T) -> T:
    """``tree`` with every array leaf strongly typed (``jnp.asarray(nan)`` and friends are weakly
    typed, but a jitted function's outputs are not: a weak leaf in a scan's initial state makes
    the second call compile the function again)."""
    import jax.numpy as jnp

    return jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.result_type(x)), tree)
