"""Dispersions: the ``[dispersions]`` scenario section and the per-run draws of a Monte Carlo.

A dispersion gives a parameter (a ``SimParams`` leaf, as ``lemsim.pytree.replace_path`` spells
it from the root, e.g. ``"propulsion.dps_exhaust_velocity_mps"``, ``"imu.gyro.fixed_drift_meru"``,
an element ``"imu.accel.bias_mps2[2]"``) or an initial-state leaf (a ``SimState`` leaf, e.g.
``"lem.omega_body_radps"``) a distribution::

    [dispersions]
    seed = 7                                  # master key (default: run.seed)
    noise = "per-run"                         # the run's noise key from its own draw, or "fixed"
    [dispersions.params]
    "propulsion.dps_exhaust_velocity_mps" = { dist = "normal", sigma = 30.0 }   # nominal + σ N(0, 1) (≈ 3 s of Isp)
    "mass.descent_dry_kg" = { dist = "truncated_normal", sigma = 20.0, low = 2000.0 }
    "imu.accel.bias_mps2" = { dist = "uniform", half_width = 3e-4 }       # nominal ± 3e-4
    "landing_radar.failed" = { dist = "bernoulli", probability = 0.05 }   # 1 with p, else nominal
    "events.at_s[0]" = { dist = "uniform", low = 300.0, high = 500.0 }   # a random event time
    [dispersions.state]
    "lem.omega_body_radps" = { dist = "normal", sigma = [1e-3, 1e-3, 1e-3] }
    [dispersions.malfunctions]
    "NAME" = 0.02                             # a catalogue malfunction (sim/malfunctions.py) from t = 0

``mean`` (the centre; default the nominal value), ``sigma``, ``low``, ``high``,
``half_width`` and ``value`` are numbers or lists the size of the leaf. A truncated normal is
the normal about the centre restricted to [low, high] (either may be left out); a uniform is
on [low, high] (absolute) or on the centre ± half_width; a Bernoulli takes ``value``
(default 1) with ``probability`` and keeps the nominal otherwise (a failure switch, a
malfunction flag). A random event time is a dispersion of ``events.at_s[k]`` (row k of the
event table, sim/events.py; ``events.value[k]`` for its value, ``events.active[k]`` with a
Bernoulli to arm it in some runs only).

Randomness: run ``i`` draws from ``fold_in(key(seed), i)``, each dispersion from
``fold_in(run_key, crc32(its name))`` — run i is the same whatever the batch it is in, the
worker or the order of the table, and adding a dispersion leaves the others' draws unchanged.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import zlib
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

Number = float | list[float]

_ELEMENT = re.compile(r"^(?P<leaf>[A-Za-z_][A-Za-z0-9_.]*)(\[(?P<k>\d+)\])?$")

#: leaves a batch shares (the frame counter, ``sim.run.batch_axes``), that fix the frame schedule, or that
#: follow from others: never dispersed
#: (an event slot's carried value follows the dispersed parameter, see ``draw``)
SHARED = {"params.dt_s", "params.lgc.enabled", "state.frame", "state.key", "state.switches.values"}

#: the id folded in for the run's noise key (``SimState.key``) with ``noise = "per-run"``
NOISE_ID = zlib.crc32(b"state.key") & 0x7FFFFFFF


class Dispersion(BaseModel):
    """One parameter's distribution."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    dist: Literal["normal", "truncated_normal", "uniform", "bernoulli"] = Field(
        description="normal: centre + σ N(0,1); truncated_normal: that, within [low, high] (a window "
                    "holding at least 1e-9 of the normal); uniform: on [low, high] or centre ± half_width; "
                    "bernoulli: value with probability, else nominal. Each value once: a leaf or its "
                    "elements, not both.")
    mean: Number | None = Field(None, description="Centre (default: the scenario's nominal value).")
    sigma: Number | None = Field(None, description="Standard deviation (normal, truncated_normal), ≥ 0.")
    low: Number | None = Field(None, description="Lower bound (truncated_normal, uniform), absolute.")
    high: Number | None = Field(None, description="Upper bound (truncated_normal, uniform), absolute.")
    half_width: Number | None = Field(None, description="uniform: half width about the centre, ≥ 0.")
    probability: float | None = Field(None, ge=0.0, le=1.0, description="bernoulli: probability of value.")
    value: Number | None = Field(None, description="bernoulli: the value taken (default 1: failed / on).")

    @model_validator(mode="after")
    def _fields(self):
        allowed = {"normal": {"mean", "sigma"}, "truncated_normal": {"mean", "sigma", "low", "high"},
                   "uniform": {"mean", "low", "high", "half_width"}, "bernoulli": {"probability", "value"}}
        given = {k for k in ("mean", "sigma", "low", "high", "half_width", "probability", "value")
                 if getattr(self, k) is not None}
        extra = sorted(given - allowed[self.dist])
        if extra:
            raise ValueError(f"{', '.join(extra)} not used by dist = {self.dist!r} "
                             f"(it takes {', '.join(sorted(allowed[self.dist]))})")
        need = {"normal": ["sigma"], "truncated_normal": ["sigma"], "bernoulli": ["probability"]}
        missing = [k for k in need.get(self.dist, []) if getattr(self, k) is None]
        if missing:
            raise ValueError(f"dist = {self.dist!r} needs {', '.join(missing)}")
        for k in ("sigma", "half_width"):
            v = getattr(self, k)
            if v is not None and np.any(np.asarray(v) < 0.0):
                raise ValueError(f"{k} must be ≥ 0")
        if self.dist == "truncated_normal":
            if np.any(np.asarray(self.sigma) <= 0.0):
                raise ValueError("sigma must be > 0 for a truncated normal")
            if self.low is None and self.high is None:
                raise ValueError("a truncated normal needs low, high or both")
        if self.dist == "uniform":
            if (self.half_width is None) == (self.low is None or self.high is None) or \
                    (self.half_width is not None and (self.low is not None or self.high is not None)):
                raise ValueError("a uniform needs low and high, or half_width (not both)")
        if self.low is not None and self.high is not None and np.any(np.asarray(self.low) >= np.asarray(self.high)):
            raise ValueError("low must be below high")
        return self


class DispersionsSection(BaseModel):
    """Monte Carlo dispersions: distributions of parameters and initial-state leaves by path."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    seed: int | None = Field(None, ge=0, le=2**63 - 2, description="Master key of the draws (default: run.seed).")
    noise: Literal["per-run", "fixed"] = Field(
        "per-run", description="per-run: each run's noise key (radar noise, ...) from its own draw; "
                               "fixed: every run uses the scenario's run.seed noise.")
    params: dict[str, Dispersion] = Field(
        default_factory=dict,
        description='SimParams leaves by path from the root, e.g. "propulsion.dps_exhaust_velocity_mps" = '
                    '{ dist = "normal", sigma = 30.0 }; an element as "imu.accel.bias_mps2[2]".')
    state: dict[str, Dispersion] = Field(
        default_factory=dict,
        description='Initial SimState leaves by path, e.g. "lem.omega_body_radps" = { dist = "normal", '
                    'sigma = 1e-3 }.')
    malfunctions: dict[str, float] = Field(
        default_factory=dict,
        description='Malfunctions of the catalogue (lemsim malfunctions) present from the start with a '
                    'probability, e.g. "rcs-jet-1-failed-off" = 0.02: every leaf it sets fails together.')

    @model_validator(mode="after")
    def _probabilities(self):
        bad = [k for k, v in self.malfunctions.items() if not 0.0 <= v <= 1.0]
        if bad:
            raise ValueError(f"malfunctions.{bad[0]}: the probability must be within [0, 1]")
        return self


@dataclasses.dataclass(frozen=True)
class Entry:
    """One checked dispersion: ``table`` ("params" or "state"), the leaf path, the element (or
    None for the whole leaf), its distribution and the leaf's nominal shape."""

    table: str
    leaf: str
    element: int | None
    dist: Dispersion
    shape: tuple

    @property
    def name(self) -> str:
        return f"{self.table}.{self.leaf}" + ("" if self.element is None else f"[{self.element}]")

    @property
    def key_id(self) -> int:
        return zlib.crc32(self.name.encode()) & 0x7FFFFFFF

    def columns(self) -> list[str]:
        """Column names of the drawn values (one per element of the drawn part)."""
        if self.table == "malfunction":
            return [self.name]
        n = int(np.prod(self.shape)) if self.element is None else 1
        if self.element is not None or self.shape == ():
            return [self.name]
        return [f"{self.name}[{k}]" for k in range(n)]


def _get(obj, path: str):
    from lemsim.sim.events import get_path

    return get_path(obj, path)


def _error(field: str, msg: str):
    from lemsim.sim.scenario import ScenarioError

    return ScenarioError(f"dispersions.{field}: {msg}")


def _check_window(field: str, d: Dispersion, nominal: np.ndarray, element: int | None) -> None:
    """Refuse a truncated normal whose [low, high] holds less than ``MIN_WINDOW_PROBABILITY`` of
    the normal it truncates (for each element of a list)."""
    centres = np.asarray(nominal, float).reshape(-1)
    centres = centres[[element]] if element is not None else centres
    size = centres.size
    at = lambda v, k: None if v is None else float(np.broadcast_to(np.asarray(v, float), (size,))[k])  # noqa: E731
    for k in range(size):
        c = at(d.mean, k) if d.mean is not None else float(centres[k])
        s, lo, hi = at(d.sigma, k), at(d.low, k), at(d.high, k)
        mass = truncation_mass(c, s, lo, hi)
        if not mass >= MIN_WINDOW_PROBABILITY:
            where = "" if size == 1 else f" (element {k})"
            a = "-inf" if lo is None else f"{(lo - c) / s:+.1f}σ"
            b = "+inf" if hi is None else f"{(hi - c) / s:+.1f}σ"
            raise _error(field, f"the window [{lo}, {hi}]{where} holds {mass:.1e} of the normal about "
                                f"{c:g} with σ {s:g} ({a} to {b}); a truncated normal's window must "
                                f"hold at least {MIN_WINDOW_PROBABILITY:g} (low and high are absolute values)")


def check(section: DispersionsSection | None, params, state) -> tuple[Entry, ...]:
    """The dispersions checked against the built scenario: every path names a float leaf (an
    unknown one is refused with "did you mean"), every list fits the leaf's size, and no shared
    leaf (``dt_s``, ``lgc.enabled``, the frame counter, the key) is dispersed."""
    from lemsim.pytree import leaf_paths

    if section is None:
        return ()
    out = []
    for table, root in (("params", params), ("state", state)):
        known = leaf_paths(root)
        for path, dist in getattr(section, table).items():
            field = f"{table}.{path}"
            m = _ELEMENT.match(path)
            leaf = m.group("leaf") if m else path
            if m is None or leaf not in known:
                near = difflib.get_close_matches(leaf, known, n=3, cutoff=0.6)
                hint = f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ""
                raise _error(field, f"no such {'parameter' if table == 'params' else 'state leaf'}{hint} "
                                    "(docs/parameters.md lists the parameter paths)")
            if f"{table}.{leaf}" in SHARED:
                raise _error(field, "is shared by every run of a batch and cannot be dispersed")
            value = np.asarray(_get(root, leaf))
            if not np.issubdtype(value.dtype, np.floating):
                raise _error(field, f"is not a float leaf ({value.dtype}) and cannot be dispersed")
            k = m.group("k")
            element = None if k is None else int(k)
            if element is not None:
                if value.ndim != 1 or element >= value.shape[0]:
                    raise _error(field, f"element [{element}] is outside the leaf's shape {value.shape}")
            drawn = () if element is not None else value.shape
            for name in ("mean", "sigma", "low", "high", "half_width", "value"):
                v = getattr(dist, name)
                if v is not None and np.ndim(v) and np.shape(v) != drawn:
                    raise _error(f"{field}.{name}", f"has {np.size(v)} values; the leaf {leaf} has shape {drawn}")
            if dist.dist == "uniform" and dist.half_width is None and dist.mean is not None:
                raise _error(f"{field}.mean", "a uniform on [low, high] takes no mean")
            # a normal, a truncated normal (whatever its window) and a uniform ± half_width draw
            # about the nominal unless a mean is given
            centred = dist.dist in ("normal", "truncated_normal") or dist.half_width is not None
            nominal = value if element is None else value[element]
            if centred and dist.mean is None and not np.all(np.isfinite(nominal)):
                raise _error(f"{field}.mean", f"the nominal value {np.asarray(nominal).tolist()} is not finite: "
                                              "give the centre (mean)" + ("" if dist.dist != "uniform"
                                                                          else ", or low and high"))
            if dist.dist == "truncated_normal":
                _check_window(field, dist, value, element)
            # one draw per value: a leaf and one of its elements, or an element twice, would draw
            # the second about the first and write one runs.parquet column twice
            for e in out:
                if (e.table, e.leaf) == (table, leaf) and (e.element is None or element is None
                                                           or e.element == element):
                    raise _error(field, f"disperses what {e.name} already does "
                                        "(a leaf and its elements each once)")
            out.append(Entry(table, leaf, element, dist, tuple(value.shape)))
    if section.malfunctions:
        from lemsim.sim import malfunctions as malf

        for name, prob in section.malfunctions.items():
            try:
                m = malf.get(name)
                for path in malf.leaves_of(name):
                    leaf, k = malf.split_path(path)
                    _get(params, leaf)
            except KeyError as exc:
                raise _error(f"malfunctions.{name}", str(exc.args[0])) from None
            out.append(Entry("malfunction", m.name, None, Dispersion(dist="bernoulli", probability=prob), ()))
    return tuple(out)


#: the least probability a truncated normal's window may hold (a window from about 6σ out):
#: less is refused as a mistake. It also keeps the draws sound: ``jax.random.truncated_normal``
#: maps a uniform through erf, whose values next to ±1 are 2e-16 apart, so it resolves a window
#: holding P to about 2e-16/P of it (here 2e-7); a window from 7.5σ out (P ≈ 3e-14) collapses
#: onto a few hundred values and the largest float
MIN_WINDOW_PROBABILITY = 1e-9


def truncation_mass(centre: float, sigma: float, low: float | None, high: float | None) -> float:
    """Φ(b) − Φ(a): the probability the normal (centre, σ) puts in [low, high] (None: unbounded),
    by erfc on the side of the window's tail, so that a window far out in either tail keeps its
    relative precision."""
    a = -math.inf if low is None else (low - centre) / sigma
    b = math.inf if high is None else (high - centre) / sigma
    if a > 0.0:                                   # in the upper tail: Q(a) − Q(b)
        return 0.5 * (math.erfc(a / math.sqrt(2.0)) - math.erfc(b / math.sqrt(2.0)))
    return 0.5 * (math.erfc(-b / math.sqrt(2.0)) - math.erfc(-a / math.sqrt(2.0)))


def _draw(d: Dispersion, key, nominal):
    """One draw of ``d`` with the shape of ``nominal`` (float64)."""
    shape = jnp.shape(nominal)
    f = lambda v: jnp.broadcast_to(jnp.asarray(v, jnp.float64), shape)  # noqa: E731
    centre = nominal if d.mean is None else f(d.mean)
    if d.dist == "normal":
        return centre + f(d.sigma) * jax.random.normal(key, shape, jnp.float64)
    if d.dist == "truncated_normal":
        sigma = f(d.sigma)
        lo = (f(-jnp.inf) if d.low is None else (f(d.low) - centre) / sigma)
        hi = (f(jnp.inf) if d.high is None else (f(d.high) - centre) / sigma)
        z = jax.random.truncated_normal(key, lo, hi, shape, jnp.float64)
        out = centre + sigma * z
        # the affine map may step one ulp past a bound: keep the draw inside it
        return jnp.clip(out, -jnp.inf if d.low is None else f(d.low), jnp.inf if d.high is None else f(d.high))
    if d.dist == "uniform":
        if d.half_width is not None:
            lo, hi = centre - f(d.half_width), centre + f(d.half_width)
        else:
            lo, hi = f(d.low), f(d.high)
        return lo + (hi - lo) * jax.random.uniform(key, shape, jnp.float64)
    hit = jax.random.bernoulli(key, d.probability, shape)
    return jnp.where(hit, f(1.0 if d.value is None else d.value), nominal)


def draw(entries: tuple[Entry, ...], noise: str, seed: int, params, state, index):
    """The values run ``index`` (a scalar, traceable) gets: ``{(table, leaf): new leaf value}``
    (an element dispersion gives the whole leaf with that element drawn) and the noise key."""
    run_key = jax.random.fold_in(jax.random.key(seed), index)
    out: dict = {}
    for e in entries:
        if e.table == "malfunction":                # one draw: every leaf it sets fails together
            from lemsim.sim import malfunctions as malf

            hit = jax.random.bernoulli(jax.random.fold_in(run_key, e.key_id), e.dist.probability)
            for path, failed in malf.leaves_of(e.leaf).items():
                leaf_path, k = malf.split_path(path)
                leaf = out.get(("params", leaf_path), jnp.asarray(_get(params, leaf_path), jnp.float64))
                if k is None:
                    leaf = jnp.where(hit, jnp.asarray(failed, jnp.float64), leaf)
                else:
                    leaf = leaf.at[k].set(jnp.where(hit, failed, leaf[k]))
                out[("params", leaf_path)] = leaf
            out[("malfunction", e.leaf)] = hit.astype(jnp.float64)
            continue
        root = params if e.table == "params" else state
        leaf = out.get((e.table, e.leaf), jnp.asarray(_get(root, e.leaf), jnp.float64))
        key = jax.random.fold_in(run_key, e.key_id)
        if e.element is None:
            leaf = _draw(e.dist, key, leaf)
        else:
            leaf = leaf.at[e.element].set(_draw(e.dist, key, leaf[e.element]))
        out[(e.table, e.leaf)] = leaf
    # a dispersed parameter that is an event slot (sim/events.py) is carried in the state: the
    # slot's starting value is the drawn one, else effective_params would restore the nominal
    table = getattr(params, "events", None)
    switches = getattr(state, "switches", None)
    if table is not None and switches is not None:
        from lemsim.sim.events import is_crew_slot, parse_slot

        vals = out.get(("state", "switches.values"), jnp.asarray(switches.values, jnp.float64))
        changed = False
        for k, slot in enumerate(table.slots):
            if is_crew_slot(slot):
                continue
            leaf, elem = parse_slot(slot)
            if ("params", leaf) in out:
                v = out[("params", leaf)]
                vals = vals.at[k].set(v if elem is None else v[elem])
                changed = True
        if changed:
            out[("state", "switches.values")] = vals
    noise_key = None
    if noise == "per-run":
        noise_key = jax.random.key_data(jax.random.fold_in(run_key, NOISE_ID))
    return out, noise_key


@dataclasses.dataclass(frozen=True)
class Plan:
    """Everything needed to draw any run's values: the checked entries, the noise mode, the
    master seed and the nominal params/state (``Plan.draws(indices)``)."""

    entries: tuple[Entry, ...]
    noise: str
    seed: int
    params: object
    state: object

    def draws(self, indices) -> tuple[dict, object]:
        """Values for runs ``indices`` (leading axis = run): ``{(table, leaf): (n, ...)}`` and the
        noise keys (n, 2) or None. Each run's draw depends on its index only."""
        idx = jnp.asarray(np.asarray(indices, dtype=np.int64))
        return _draw_batch(self.entries, self.noise, self.seed)(self.params, self.state, idx)

    def columns(self, values: dict) -> dict[str, np.ndarray]:
        """The drawn values as named columns (``params.propulsion.dps_exhaust_velocity_mps``, ``…[k]``)."""
        out = {}
        for e in self.entries:
            v = np.asarray(values[(e.table, e.leaf)])
            n = v.shape[0]
            if e.table == "malfunction":
                out[e.name] = v
            elif e.element is not None:
                out[e.name] = v[:, e.element]
            elif v.ndim == 1:
                out[e.name] = v
            else:
                flat = v.reshape(n, -1)
                for k, col in enumerate(e.columns()):
                    out[col] = flat[:, k]
        return out

    def apply_one(self, params, state, values: dict, noise_key, i: int):
        """Params and state of run ``i`` of a draw (row ``i`` of ``draws``), set by
        ``replace_path`` (the single-run path: ``lemsim rerun``)."""
        from lemsim.pytree import replace, replace_path

        for (table, leaf), v in values.items():
            if table == "params":
                params = replace_path(params, leaf, v[i])
            elif table == "state":
                state = replace_path(state, leaf, v[i])
        if noise_key is not None:
            state = replace(state, key=jnp.asarray(noise_key[i]))
        return params, state


def _draw_batch_impl(entries, noise, seed):
    def fn(params, state, idx):
        return jax.vmap(lambda i: draw(entries, noise, seed, params, state, i))(idx)

    return jax.jit(fn)


_draw_cache: dict = {}


def _draw_batch(entries, noise, seed):
    k = (repr(entries), noise, seed)
    if k not in _draw_cache:
        _draw_cache[k] = _draw_batch_impl(entries, noise, seed)
    return _draw_cache[k]


def plan(built) -> Plan:
    """The dispersion plan of a built scenario (no ``[dispersions]``: no entries, the runs
    differ only by their noise key)."""
    scn = built.scenario
    section = getattr(scn, "dispersions", None)
    entries = check(section, built.params, built.state)
    seed = scn.run.seed if section is None or section.seed is None else section.seed
    noise = "per-run" if section is None else section.noise
    return Plan(entries=entries, noise=noise, seed=int(seed), params=built.params,
                state=built.state)
