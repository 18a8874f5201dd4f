"""Sensitivities: the Jacobian of a run's summary figures with respect to chosen parameters,
by forward-mode autodiff through the whole closed-loop run.

The run is the single run of ``sim.run.run`` — the same chunks, judged the same way between
them — with each chunk pushed forward by ``jax.jvp`` for every direction at once (``vmap`` over
the tangents: ``jacfwd`` over the chunked scan). The figures (``FIGURES``) are the summary's
(``analysis.summary``), as far as a run has them (``figure_records``):

- a landing: the touchdown record (time, vertical and horizontal speed, tilt, position —
  latitude, longitude and, with the LGC, the miss downrange / crossrange of the target site) and
  the DPS propellant of the last kept record;
- every run: the APS propellant left (an ascent's at its cut-off record) and, unless it ended at a
  touchdown, the RCS propellant left; off the surface at the end, the final orbit's periapsis and
  apoapsis altitudes;
- an ascent (sheet N) once the LGC has cut the engine off: the cut-off signal's time, and at the
  cut-off record (``summary.ascent_records``) the altitude, horizontal and radial speeds, the
  insertion orbit's apsides and the burn's Δv; in mode (a) the intercept miss;
- a rendezvous (program 3): the final range, range rate, relative speed and the burns' Δv.

Touchdown is an event inside a frame: ``sim.step`` interpolates the contact instant and point
from the end-of-frame altitude and velocity (``τ = h/ḣ``), so the touchdown time and position
are continuous, and differentiable, in every parameter even when the contact frame changes;
the derivative is that of the interpolated contact (exact to first order in the frame). The
touchdown speeds and tilt are those at the end of the contact frame: their derivative holds the
contact frame fixed (a parameter change that moves the contact across a frame boundary moves
them by one frame's acceleration, ≈ 0.015 m/s in the final descent). After touchdown the state
is frozen, so nothing later changes the figures. The propellant is that of the first record
after the contact, and the engine burns on until the LGC cuts it; that record moves with the
contact on average (a Monte Carlo's runs cross record boundaries), so the propellant's
derivative includes the burn's shift, −ṁ δt_td (ṁ the DPS flow of the record before the contact:
≈ 15 kg per σ of the exhaust velocity on the dispersed descent, docs/performance.md).

The ascent's cut-off is an event in time too: the LGC schedules the engine-off signal at a
continuous time (N-47, N-51: T_GO − T_E into the cycle) and the engine takes the fraction of the
frame before it (``lgc.ascent.ascent_cutoff``), so the cut-off time and the insertion state are
differentiable; the cut-off record moves with the cut-off as the touchdown's does, and the figures
read there follow it (``figures``)."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from lemsim import jitcache
from lemsim.numerics import value_with_derivative
from lemsim.sim.state import Inputs

_PATH = re.compile(r"^(?P<leaf>[A-Za-z_][A-Za-z0-9_.]*)(\[(?P<k>\d+)\])?$")

#: the figures (row order of the Jacobian), each as ``analysis.summary`` names it; a run has those
#: that mean something for it (``figure_records``), the others are NaN
TOUCHDOWN_FIGURES = ("touchdown_time_s", "touchdown_latitude_deg", "touchdown_longitude_deg",
                     "touchdown_vertical_speed_mps", "touchdown_horizontal_speed_mps", "touchdown_tilt_deg")
MISS_FIGURES = ("miss_downrange_m", "miss_crossrange_m", "miss_m")
ORBIT_FIGURES = ("periapsis_altitude_m", "apoapsis_altitude_m")
ASCENT_FIGURES = ("cutoff_time_s", "cutoff_altitude_m", "cutoff_horizontal_speed_mps", "cutoff_radial_speed_mps",
                  "insertion_apoapsis_altitude_m", "insertion_periapsis_altitude_m", "burn_delta_v_mps",
                  "intercept_miss_m")
RENDEZVOUS_FIGURES = ("final_range_m", "final_range_rate_mps", "final_relative_speed_mps", "rendezvous_delta_v_mps")
FIGURES = (*TOUCHDOWN_FIGURES, *MISS_FIGURES, "dps_propellant_left_kg", "aps_propellant_left_kg",
           "rcs_propellant_left_kg", *ORBIT_FIGURES, *ASCENT_FIGURES, *RENDEZVOUS_FIGURES)

#: the records' channels the figures read, recorded with their tangents (``end_check_chunk``)
_XYZ = tuple(f"{q}_{a}_{u}" for q, u in (("true.position", "m"), ("true.velocity", "mps"),
                                         ("csm.position", "m"), ("csm.velocity", "mps")) for a in "xyz")
TANGENT_CHANNELS = ("true.altitude_m", "true.delta_v_mps", "dps.propellant_kg", "aps.propellant_kg",
                    "rcs.propellant_kg", *_XYZ)
#: the records figure_records picks: the last kept one, the ascent's cut-off record and the record
#: before its ignition (``summary.ascent_records``)
RECORDS = ("last", "cutoff", "before_ignition")


@dataclasses.dataclass(frozen=True)
class Wrt:
    """A differentiation variable: ``table`` ("params" or "state"), leaf path and element."""

    table: str
    leaf: str
    element: int | None
    name: str


def parse_wrt(spec: str, params, state) -> list[Wrt]:
    """``"propulsion.dps_exhaust_velocity_mps,state.lem.velocity_mps[2]"`` into variables (a
    vector leaf without an element: one variable per element). Paths as ``lemsim.pytree.replace_path`` spells them;
    ``state.`` selects an initial-state leaf. Unknown paths: ``ScenarioError`` with near names."""
    import difflib

    from lemsim.pytree import leaf_paths
    from lemsim.sim.scenario import ScenarioError

    out = []
    for raw in [x.strip() for x in spec.split(",") if x.strip()]:
        table, path = ("state", raw[len("state."):]) if raw.startswith("state.") else ("params", raw)
        root = params if table == "params" else state
        m = _PATH.match(path)
        known = leaf_paths(root)
        if m is None or m.group("leaf") not in known:
            near = difflib.get_close_matches(m.group("leaf") if m else path, known, n=3, cutoff=0.6)
            hint = f"; did you mean {' or '.join(repr(n) for n in near)}?" if near else ""
            raise ScenarioError(f"--wrt {raw}: no such {'parameter' if table == 'params' else 'state leaf'}{hint}")
        leaf = m.group("leaf")
        value = np.asarray(_get(root, leaf))
        if not np.issubdtype(value.dtype, np.floating):
            raise ScenarioError(f"--wrt {raw}: not a float leaf ({value.dtype})")
        prefix = "state." if table == "state" else ""
        if m.group("k") is not None:
            k = int(m.group("k"))
            if value.ndim != 1 or k >= value.shape[0]:
                raise ScenarioError(f"--wrt {raw}: element [{k}] is outside the leaf's shape {value.shape}")
            out.append(Wrt(table, leaf, k, f"{prefix}{leaf}[{k}]"))
        elif value.ndim == 0:
            out.append(Wrt(table, leaf, None, f"{prefix}{leaf}"))
        elif value.ndim == 1:
            out.extend(Wrt(table, leaf, k, f"{prefix}{leaf}[{k}]") for k in range(value.shape[0]))
        else:
            raise ScenarioError(f"--wrt {raw}: give one element of the {value.shape} leaf")
    if not out:
        raise ScenarioError("--wrt: give at least one parameter path")
    return out


def with_variable(p, s, var, new):
    """``(p, s)`` with one variable (anything with ``table``, ``leaf`` and ``element``: a
    :class:`Wrt`, a ``lincov.Variable``) set to ``new(old)``, old its value as float (the leaf, or
    its element)."""
    from lemsim.pytree import replace_path

    value = np.array(_get(p if var.table == "params" else s, var.leaf), dtype=float)
    if var.element is None:
        value = np.asarray(new(value))
    else:
        value[var.element] = new(value[var.element])
    if var.table == "params":
        return replace_path(p, var.leaf, value), s
    return p, replace_path(s, var.leaf, value)


def _get(obj, path):
    from lemsim.sim.events import get_path

    return get_path(obj, path)


def _is_float(x) -> bool:
    return jnp.issubdtype(x.dtype if hasattr(x, "dtype") else np.result_type(x), jnp.floating)


def _split(tree):
    """(float leaves, integer leaves, treedef, mask): integer leaves (frame, key) are carried
    beside the differentiated float leaves."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    mask = tuple(bool(_is_float(x)) for x in leaves)
    return ([x for x, m in zip(leaves, mask) if m], [x for x, m in zip(leaves, mask) if not m], treedef, mask)


def _merge(treedef, mask, floats, ints):
    fi, ii = iter(floats), iter(ints)
    return jax.tree_util.tree_unflatten(treedef, [next(fi) if m else next(ii) for m in mask])


def _tangents(tree, wrt: list[Wrt], table: str):
    """Tangent basis (K, leaf...) for the float leaves of ``tree``: 1 at each variable of ``table``."""
    paths = _float_paths(tree)
    floats = [x for x in jax.tree_util.tree_leaves(tree) if _is_float(x)]
    out = []
    for path, x in zip(paths, floats):
        t = np.zeros((len(wrt),) + np.shape(x))
        for j, w in enumerate(wrt):
            if w.table == table and w.leaf == path:
                if w.element is None:
                    t[j] = 1.0
                else:
                    t[j, w.element] = 1.0
        out.append(t)                      # host arrays: the chunk's call moves the ones it takes
    return out


def _float_paths(tree) -> list[str]:
    from lemsim.analysis.montecarlo import _dotted

    return [_dotted(kp) for kp, x in jax.tree_util.tree_flatten_with_path(tree)[0] if _is_float(x)]


def _pick(xs, mask, keep=True):
    return [x for x, m in zip(xs, mask) if m == keep]


def _unpick(mask, picked, rest):
    pi, ri = iter(picked), iter(rest)
    return [next(pi) if m else next(ri) for m in mask]


#: primitives whose derivative is 0 (JAX's jvp rules): their outputs carry no tangent
_ZERO_DERIVATIVE = frozenset({"stop_gradient", "floor", "ceil", "round", "sign"})


def _carries_tangent(var) -> bool:
    return jnp.issubdtype(var.aval.dtype, jnp.inexact)


def _fixed_point(carry: list[bool], through) -> tuple[list[bool], list[bool]]:
    """Grow the dependence mask ``carry`` of a loop's carried values until one more pass of the
    body (``through(carry)`` -> the body's output mask, carry first) adds none: (carry, last output)."""
    while True:
        out = through(carry)
        new = [a or b for a, b in zip(carry, out)]
        if new == carry:
            return carry, out
        carry = new


def _dependence(jaxpr, nz_in: list[bool]) -> list[bool]:
    """Which outputs of ``jaxpr`` (a ``Jaxpr``) can have a non-zero tangent when the inputs
    ``nz_in`` do: forward dependence through the float values, as JAX's symbolic zeros follow
    it (integer and boolean values carry none; floor, sign … cut it). ``cond`` is followed per
    branch, ``scan`` / ``while`` to the fixed point of their carry, calls into their body; any
    other primitive (custom rules included) makes every float output depend on every input."""
    from jax.extend.core import Literal

    nz = {v: f for v, f in zip(jaxpr.invars, nz_in)}

    def get(v):
        return False if isinstance(v, Literal) else nz.get(v, False)

    for eqn in jaxpr.eqns:
        ins = [get(v) for v in eqn.invars]
        name, prm = eqn.primitive.name, eqn.params
        if not any(ins) or name in _ZERO_DERIVATIVE:
            outs = [False] * len(eqn.outvars)
        elif name == "cond":
            outs = [any(o) for o in zip(*[_dependence(br.jaxpr, ins[1:]) for br in prm["branches"]])]
        elif name == "scan":
            nc, nk = prm["num_consts"], prm["num_carry"]
            carry, out = _fixed_point(ins[nc:nc + nk],
                                      lambda c: _dependence(prm["jaxpr"].jaxpr, ins[:nc] + c + ins[nc + nk:]))
            outs = carry + out[nk:]
        elif name == "while":
            cn, bn = prm["cond_nconsts"], prm["body_nconsts"]
            outs, _ = _fixed_point(ins[cn + bn:], lambda c: _dependence(prm["body_jaxpr"].jaxpr, ins[cn:cn + bn] + c))
        elif name in ("jit", "pjit", "closed_call", "core_call"):
            inner = prm.get("jaxpr", prm.get("call_jaxpr"))
            outs = _dependence(getattr(inner, "jaxpr", inner), ins)
        else:
            outs = [True] * len(eqn.outvars)
        for v, o in zip(eqn.outvars, outs):
            nz[v] = bool(o) and _carries_tangent(v)
    return [get(v) and _carries_tangent(v) for v in jaxpr.outvars]


_STATE_CLOSURE: dict = {}


def _nonzero_state(p_def, p_mask, s_def, s_mask, p_diff, s_diff0, pf, pi, sf, si) -> tuple[bool, ...]:
    """The float state leaves whose tangent can be non-zero in a run differentiated w.r.t. the
    parameter leaves ``p_diff`` and the initial-state leaves ``s_diff0`` (masks over the float
    leaves): the smallest set that contains ``s_diff0`` and is closed under one frame
    (``_dependence`` on the step's jaxpr). A leaf outside it depends on none of the variables:
    its tangent is exactly 0 all run. Depends only on the trees' structure; cached."""
    from lemsim.sim.step import step

    key = (p_def, p_mask, s_def, s_mask, p_diff, s_diff0)
    if key in _STATE_CLOSURE:
        return _STATE_CLOSURE[key]
    jkey = (p_def, p_mask, s_def, s_mask)
    if jkey not in _STATE_CLOSURE:
        u = Inputs.none()
        _STATE_CLOSURE[jkey] = jax.make_jaxpr(
            lambda a, b: _split(step(_merge(p_def, p_mask, a, pi), _merge(s_def, s_mask, b, si), u))[0])(pf, sf)
    jaxpr = _STATE_CLOSURE[jkey].jaxpr
    s_diff, _ = _fixed_point(list(s_diff0), lambda c: _dependence(jaxpr, list(p_diff) + c))
    _STATE_CLOSURE[key] = tuple(s_diff)
    return _STATE_CLOSURE[key]


def tangent_sets(p, s, wrt: list[Wrt]):
    """The split trees and which float leaves carry tangents: ``(pf, pi, p_def, p_mask, sf, si,
    s_def, s_mask, p_diff, s_diff)``. Only the variables' own parameter leaves and the state leaves
    that can depend on them (``_nonzero_state``) carry tangents: every other tangent is exactly 0
    all run (dense zeros would be pushed through every frame for nothing: dt, the Moon's rotation,
    the gains …)."""
    pf, pi, p_def, p_mask = _split(p)
    sf, si, s_def, s_mask = _split(s)
    p_diff = tuple(path in {w.leaf for w in wrt if w.table == "params"} for path in _float_paths(p))
    s_diff0 = tuple(path in {w.leaf for w in wrt if w.table == "state"} for path in _float_paths(s))
    s_diff = _nonzero_state(p_def, p_mask, s_def, s_mask, p_diff, s_diff0, pf, pi, sf, si)
    return pf, pi, p_def, p_mask, sf, si, s_def, s_mask, p_diff, s_diff


@dataclasses.dataclass
class TangentRun:
    """A run pushed forward along the variables ``wrt`` one chunk of ``records_per_chunk``
    records at a time: the values and their tangents together (forward mode), what
    :func:`sensitivity` steps — and what scripts that look inside the run step too
    (benchmarks/lincov_track.py, tangent_growth.py, sweep_track.py). ``sf``/``si`` are the
    state's float and integer leaves, ``ts`` the carried float leaves' tangents (K, …)."""

    wrt: list
    pf: list
    pi: list
    p_def: object
    p_mask: tuple
    sf: list
    si: list
    s_def: object
    s_mask: tuple
    p_diff: tuple
    s_diff: tuple
    tp: list
    ts: list
    stops: object
    chunk: object
    paths: list                  # the state's float leaves' dotted paths, in ``sf``'s order

    @classmethod
    def start(cls, p, s, wrt: list[Wrt], frames_per_record: int, records_per_chunk: int, stops) -> TangentRun:
        pf, pi, p_def, p_mask, sf, si, s_def, s_mask, p_diff, s_diff = tangent_sets(p, s, wrt)
        tp = _pick(_tangents(p, wrt, "params"), p_diff)
        ts = _pick(_tangents(s, wrt, "state"), s_diff)
        chunk = _jvp_chunk_fn(frames_per_record, records_per_chunk, p_def, p_mask, s_def, s_mask, p_diff, s_diff)
        return cls(wrt, pf, pi, p_def, p_mask, sf, si, s_def, s_mask, p_diff, s_diff, tp, ts, stops, chunk,
                   _float_paths(s))

    def rechunk(self, frames_per_record: int, records_per_chunk: int) -> None:
        """From here on, chunks of ``records_per_chunk`` records of ``frames_per_record`` frames
        (e.g. one frame a record through a window of the run; benchmarks/jet_track.py)."""
        self.chunk = _jvp_chunk_fn(frames_per_record, records_per_chunk, self.p_def, self.p_mask, self.s_def,
                                   self.s_mask, self.p_diff, self.s_diff)

    def step(self):
        """One chunk: (float telemetry, its tangents, integer telemetry with the end codes)."""
        (self.sf, tel), (self.ts, tel_tan), (self.si, tel_i) = self.chunk(self.pf, self.pi, self.sf, self.si,
                                                                          self.stops, self.tp, self.ts)
        return tel, tel_tan, tel_i

    @functools.cached_property
    def carried(self) -> list[str]:
        """The paths of the float leaves that carry tangents, in ``ts``'s order."""
        return [path for path, d in zip(self.paths, self.s_diff) if d]

    def value(self, path: str) -> np.ndarray:
        return np.asarray(self.sf[self.paths.index(path)])

    def tangent(self, path: str) -> np.ndarray:
        """(K, *leaf) tangents of the state leaf ``path`` (0 where it carries none)."""
        if path in self.carried:
            return np.asarray(self.ts[self.carried.index(path)])
        return np.zeros((len(self.wrt), *np.shape(self.value(path))))


def figure_records(p, s, series: dict, reason: str) -> tuple[dict, np.ndarray]:
    """Where a run's figures are read, on the host: (the index of each of ``RECORDS`` in the run's
    kept records ``series`` — channel -> array, ``time_s`` and ``true.landed`` among them —; the
    mask of the ``FIGURES`` the run has). The figures a run has are the summary's (``analysis.summary``):
    the touchdown's after a touchdown (the miss when the LGC flew the descent), the propellants,
    the orbit's apsides when the run ends off the surface, the ascent's cut-off figures once the
    LGC has cut the engine off and the cut-off record is kept, the rendezvous figures once program
    3 has run. Not the RCS propellant after a touchdown: its record moves with the contact, and the
    RCS use between them has no model here (``figures``)."""
    from lemsim.analysis.summary import ascent_records

    t = np.asarray(series["time_s"])
    last = len(t) - 1
    have = dict.fromkeys(FIGURES, False)
    have.update(dps_propellant_left_kg=True, aps_propellant_left_kg=True, rcs_propellant_left_kg=reason != "touchdown")
    mission = p.mission is not None and s.mission is not None
    if math.isfinite(float(s.touchdown.time_s)) and (reason == "touchdown" or mission):
        have.update(dict.fromkeys(TOUCHDOWN_FIGURES, True))
        lgc_descent = p.lgc is not None and s.lgc is not None and float(p.lgc.program) < 0.5 \
            and math.isfinite(float(s.lgc.pdi_time_s))
        have.update(dict.fromkeys(MISS_FIGURES, lgc_descent))
    if not float(np.asarray(series["true.landed"])[last]) > 0.5:
        have.update(dict.fromkeys(ORBIT_FIGURES, True))             # (NaN for an escape: e ≥ 1)
    idx = {"last": last, "cutoff": last, "before_ignition": 0}      # (the APS propellant's record is "cutoff")
    if p.lgc is not None and s.lgc is not None and float(s.lgc.ascent.phase) > 0.5:
        a = s.lgc.ascent
        t_cut = float(a.cutoff_time_s)
        k, k0 = ascent_records(t, float(a.ignition_time_s), t_cut)
        if math.isfinite(t_cut) and float(a.phase) >= 3.5:
            have["cutoff_time_s"] = True
            if k is not None:
                idx.update(cutoff=k, before_ignition=k0)
                have.update(dict.fromkeys(ASCENT_FIGURES[1:-1], True))
                have["intercept_miss_m"] = (float(p.lgc.ascent.mode) > 0.5
                                            and math.isfinite(float(a.planned_intercept_s)))
    if p.lgc is not None and s.lgc is not None and s.lgc.rendezvous is not None \
            and float(s.lgc.rendezvous.stage) > 0.5:
        have.update(dict.fromkeys(RENDEZVOUS_FIGURES, True))
    return idx, np.array([have[f] for f in FIGURES])


def record_constants(series: dict, idx: dict, reason: str) -> dict:
    """What ``figures`` takes from the records without a derivative: the DPS flow of the record
    before a touchdown (0 otherwise) and the cut-off record's time."""
    last, flow = idx["last"], np.asarray(series["dps.flow_kgps"])
    return {"flow": np.asarray(float(flow[last - 1]) if reason == "touchdown" and last >= 1 else 0.0),
            "cutoff_record_time_s": np.asarray(float(np.asarray(series["time_s"])[idx["cutoff"]]))}


def pick_records(series: dict, idx: dict, axis: int = -1) -> dict:
    """The ``TANGENT_CHANNELS`` of ``series`` at the ``RECORDS`` of ``idx`` (``figure_records``):
    ``figures``' record argument (``axis``: the records' axis; for tangents (K, n) arrays)."""
    return {r: {c: np.take(np.asarray(series[c]), idx[r], axis=axis) for c in TANGENT_CHANNELS} for r in RECORDS}


def figures(p, s, rec: dict, const: dict, has_lgc: bool) -> jnp.ndarray:
    """The figure vector (``FIGURES``, in jnp) from the final state, the records ``rec``
    (``pick_records``) and their constants (``record_constants``); a figure the run does not have
    is whatever its formula gives there (the mask of ``figure_records`` says which to keep).
    Formulas as ``analysis.summary``'s.

    Where a figure is read at a record that moves with an event (on average over a Monte Carlo,
    whose runs cross record boundaries), its derivative follows the record (``value_with_derivative``):
    the DPS propellant at the record after the contact −ṁ δt_td (ṁ the DPS flow of the record
    before the contact); the ascent's cut-off altitude, radial and horizontal speed at the record
    after the cut-off their two-body rates × δt_cut (ḣ = v_r, v̇_r = −μ/r² + v_h²/r,
    v̇_h = −v_r v_h/r; the apsides, the burn's Δv and the APS propellant do not move in the coast).
    The rest are pathwise (the end time is fixed)."""
    from lemsim.analysis.summary import touchdown_miss
    from lemsim.lgc.conics import state_to_elements
    from lemsim.lgc.kepler import kepler_universal
    from lemsim.vehicle.csm import csm_state_at
    from lemsim.world.moon import latlon_from_s

    deg = 180.0 / jnp.pi
    nan = jnp.asarray(jnp.nan)
    sg = jax.lax.stop_gradient
    last, cut, ign = rec["last"], rec["cutoff"], rec["before_ignition"]
    vec = lambda r, q, u: jnp.stack([r[f"{q}_{a}_{u}"] for a in "xyz"])  # noqa: E731
    mu, radius = p.mu_m3ps2, p.terrain.reference_radius_m

    def apsides(r, v):
        el = state_to_elements(r, v, mu)
        a, e = el.semi_major_axis_m, el.eccentricity
        return a * (1.0 - e) - radius, a * (1.0 + e) - radius

    td = s.touchdown
    lat, lon, _ = latlon_from_s(td.position_s_m)
    if has_lgc:
        m = touchdown_miss(p, s)
        miss = [m["miss_downrange_m"], m["miss_crossrange_m"], m["miss_m"]]
    else:
        miss = [nan, nan, nan]
    # the record moves with the contact: −ṁ δt_td in derivative, nothing in value
    prop = value_with_derivative(last["dps.propellant_kg"], last["dps.propellant_kg"] - sg(const["flow"]) * td.time_s)
    r, v = vec(last, "true.position", "m"), vec(last, "true.velocity", "mps")
    peri, apo = apsides(r, v)
    out = [td.time_s, lat * deg, lon * deg, td.vertical_speed_mps, td.horizontal_speed_mps, td.tilt_rad * deg,
           *miss, prop, cut["aps.propellant_kg"], last["rcs.propellant_kg"], peri, apo]   # (cut = last: no cut-off)
    # the ascent's cut-off record
    asc = s.lgc.ascent if s.lgc is not None else None
    t_cut = jnp.where(jnp.isfinite(asc.cutoff_time_s), asc.cutoff_time_s, 0.0) if asc is not None else nan
    rc, vc = vec(cut, "true.position", "m"), vec(cut, "true.velocity", "mps")
    rn = jnp.linalg.norm(rc)
    up = rc / rn
    vr = jnp.dot(vc, up)
    vh = jnp.linalg.norm(vc - vr * up)
    follow = lambda x, rate: value_with_derivative(x, x + sg(rate) * t_cut)  # noqa: E731
    i_peri, i_apo = apsides(rc, vc)
    if asc is not None and p.lgc is not None:
        t_i = asc.planned_intercept_s
        t_k = const["cutoff_record_time_s"]
        r_ti, _ = kepler_universal(rc, vc, jnp.where(jnp.isfinite(t_i), t_i - t_k, 0.0), mu)
        c_r, _ = csm_state_at(s.csm, jnp.where(jnp.isfinite(t_i), t_i, 0.0) - s.csm.time_since_epoch_s, mu)
        i_miss = jnp.linalg.norm(r_ti - c_r)
    else:
        i_miss = nan
    out += [asc.cutoff_time_s if asc is not None else nan, follow(cut["true.altitude_m"], vr),
            follow(vh, -vr * vh / rn), follow(vr, -mu / rn ** 2 + vh ** 2 / rn), i_apo, i_peri,
            cut["true.delta_v_mps"] - ign["true.delta_v_mps"], i_miss]
    # the rendezvous, at the last record
    rho = vec(last, "csm.position", "m") - r
    rho_dot = vec(last, "csm.velocity", "mps") - v
    rng = jnp.linalg.norm(rho)
    rdv = s.lgc.rendezvous.total_dv_mps if s.lgc is not None and s.lgc.rendezvous is not None else nan
    out += [rng, jnp.dot(rho, rho_dot) / rng, jnp.linalg.norm(rho_dot), rdv]
    return jnp.stack([jnp.asarray(x, dtype=jnp.float64) for x in out])


@dataclasses.dataclass
class Sensitivity:
    wrt: list[str]
    figures: list[str]
    values: np.ndarray            # (F,) the nominal figures
    jacobian: np.ndarray          # (F, K) d figure / d variable
    nominal: list[float]          # (K,) the variables' nominal values
    end_reason: str
    end_time_s: float

    def to_dict(self) -> dict:
        from lemsim.analysis.summary import jsonable

        return jsonable({"wrt": self.wrt, "nominal": self.nominal, "figures": self.figures,
                         "values": self.values, "jacobian": self.jacobian, "end_reason": self.end_reason,
                         "end_time_s": self.end_time_s})

    def table(self) -> str:
        """A plain-text table: figure, value, then d figure / d variable per variable."""
        from lemsim.analysis.summary import unit_of

        head = ["figure", "value", *[f"d/d {w}" for w in self.wrt]]
        rows = [head]
        for i, f in enumerate(self.figures):
            if not math.isfinite(self.values[i]):
                continue
            rows.append([f"{f} [{unit_of(f)}]", f"{self.values[i]:.6g}",
                         *[f"{self.jacobian[i, j]:.6g}" for j in range(len(self.wrt))]])
        widths = [max(len(r[c]) for r in rows) for c in range(len(head))]
        return "\n".join("  ".join(x.rjust(w) if c else x.ljust(w) for c, (x, w) in enumerate(zip(r, widths)))
                         for r in rows) + "\n"


def sensitivity(built, wrt_spec: str, progress=None) -> Sensitivity:
    """The Jacobian of ``FIGURES`` w.r.t. the ``wrt_spec`` variables through the whole run of
    ``built`` (the end conditions of ``sim.run.run``)."""
    from lemsim.analysis.summary import end_reason
    from lemsim.sim.run import END_REASONS, NonFiniteError, stops_of

    p, s, cfg = built.params, built.state, built.config
    wrt = parse_wrt(wrt_spec, p, s)
    # chunks of at most CHUNK_RECORDS records (the built-ins' 50 are kept); no record is pushed
    # forward after the end (sim.run.records_to_end)
    rpc = min(cfg.records_per_chunk, CHUNK_RECORDS)
    tr = TangentRun.start(p, s, wrt, cfg.frames_per_record, rpc, stops_of(cfg))
    record_dt = cfg.frames_per_record * float(p.dt_s)
    end_record = int(round(cfg.duration_s / record_dt))
    done = 0
    reason = "end time"
    kept, kept_tan = [], []                    # the kept records of each chunk, and their tangents
    while done < end_record:
        tr.stops = stops_of(cfg, end_record - done)          # nothing flown past the end time
        tel, tel_tan, tel_i = tr.step()
        tel_np = {k: np.asarray(v) for k, v in tel.items()}
        n = min(rpc, end_record - done)
        finite = tel_np["finite"] > 0.5
        if not finite[:n].all():
            raise NonFiniteError(int(np.asarray(tel_i["frame"])[int(np.argmin(finite[:n]))]),
                                 float(tel_np["time_s"][int(np.argmin(finite[:n]))]), [])
        ends = np.asarray(tel_i["end"])
        hits = np.nonzero(ends[:n])[0]
        cut = n
        done += n
        if progress is not None:
            progress(min(done * record_dt, cfg.duration_s))
        if hits.size:
            cut = int(hits[0]) + 1
            reason = END_REASONS[int(ends[hits[0]])]
        kept.append({k: v[:cut] for k, v in tel_np.items()})
        kept_tan.append({k: np.asarray(v)[:, :cut] for k, v in tel_tan.items()})
        if hits.size:
            break
    if not kept:
        raise ValueError("the run is shorter than one record: nothing to differentiate")
    series = {k: np.concatenate([c[k] for c in kept]) for k in kept[0]}
    series_tan = {k: np.concatenate([c[k] for c in kept_tan], axis=1) for k in kept_tan[0]}
    final = _merge(tr.s_def, tr.s_mask, tr.sf, tr.si)
    idx, have = figure_records(p, final, series, reason)
    has_lgc = bool(have[FIGURES.index("miss_m")])
    vals, jac = _figures_fn(tr.p_def, tr.p_mask, tr.s_def, tr.s_mask, tr.p_diff, tr.s_diff, has_lgc)(
        tr.pf, tr.pi, tr.sf, tr.si, pick_records(series, idx), record_constants(series, idx, reason), tr.tp, tr.ts,
        pick_records(series_tan, idx))
    vals, jac = np.array(vals), np.array(jac).T
    vals[~have] = np.nan
    jac[~have] = np.nan
    nominal = []
    for w in wrt:
        v = np.asarray(_get(p if w.table == "params" else built.state, w.leaf))
        nominal.append(float(v if w.element is None else v[w.element]))
    summary_like = {f: vals[FIGURES.index(f)] for f in ("touchdown_vertical_speed_mps",
                                                        "touchdown_horizontal_speed_mps", "touchdown_tilt_deg")}
    return Sensitivity(wrt=[w.name for w in wrt], figures=list(FIGURES), values=vals, jacobian=jac,
                       nominal=nominal, end_reason=end_reason(reason, summary_like),
                       end_time_s=float(series["time_s"][idx["last"]]))


#: the sensitivity's chunk length at most, in records
CHUNK_RECORDS = 50


@functools.lru_cache(maxsize=8)
def _figures_fn(p_def, p_mask, s_def, s_mask, p_diff, s_diff, has_lgc: bool):
    """jit(p floats, p ints, s floats, s ints, the records, their constants, K param tangents,
    K state tangents, K record tangents) -> (figures, (K, figures) tangents): :func:`figures`
    pushed forward along every direction (one compile per structure, not per call)."""

    def one(pf, pi, sf, si, rec, const, tp_k, ts_k, rt_k):
        pd, pc = _pick(pf, p_diff), _pick(pf, p_diff, False)
        sd, sc = _pick(sf, s_diff), _pick(sf, s_diff, False)

        def fig(pd_, sd_, r):
            return figures(_merge(p_def, p_mask, _unpick(p_diff, pd_, pc), pi),
                           _merge(s_def, s_mask, _unpick(s_diff, sd_, sc), si), r, const, has_lgc)

        return jax.jvp(fig, (pd, sd, rec), (tp_k, ts_k, rt_k))

    return jax.jit(jax.vmap(one, in_axes=(None, None, None, None, None, None, 0, 0, 0), out_axes=(None, 0)))


def end_check_chunk(frames_per_record: int, records_per_chunk: int):
    """``sim.run.chunk_function``'s scan (``sim.run.records_to_end``: no records flown after the
    end) with only the channels the end conditions and the figures need (``TANGENT_CHANNELS``;
    the full telemetry's visual and IMU channels would be pushed forward for nothing: XLA drops
    them, ``sim.run.recorded_channels``), plus a flag of a non-finite rigid-body state (the full
    run checks every channel)."""
    from lemsim.sim.run import records_to_end, recorded_channels
    from lemsim.sim.step import advance
    from lemsim.vehicle import propulsion as prop

    u = Inputs.none()
    channels = recorded_channels(("time_s", "frame", *TANGENT_CHANNELS))

    def observe(p, s):
        finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(s.lem)]))
        return {**channels(p, s),
                "dps.flow_kgps": jax.lax.stop_gradient(prop.forces_and_torques(
                    p.propulsion, jnp.zeros(3), s.dps_throttle, jnp.zeros(2), 0.0, jnp.zeros(16),
                    s.staged)[2]),
                "finite": finite.astype(jnp.float64)}

    def chunk(p, s, stops):
        return records_to_end(lambda p, st, go: advance(p, st, u, frames_per_record, go), observe, p, s,
                              records_per_chunk, stops, False)

    return chunk


@functools.lru_cache(maxsize=8)
def _jvp_chunk_fn(frames_per_record: int, records_per_chunk: int, p_def, p_mask, s_def, s_mask, p_diff, s_diff):
    """jit(p floats, p ints, s floats, s ints, stops, K param tangents, K state tangents) ->
    (s floats, float telemetry), (K s-float tangents, K propellant tangents), (s ints, integer
    telemetry with the records' end codes under "end"): the chunk pushed forward along every
    direction at once. Tangents only for the float leaves ``p_diff`` / ``s_diff`` select
    (``_nonzero_state``); the others are constants."""
    fn = end_check_chunk(frames_per_record, records_per_chunk)

    def f(pd, pc, pi, sd, sc, si, stops):
        st, tel, ends = fn(_merge(p_def, p_mask, _unpick(p_diff, pd, pc), pi),
                           _merge(s_def, s_mask, _unpick(s_diff, sd, sc), si), stops)
        floats, ints, _, _ = _split(st)
        tel_f = {k: v for k, v in tel.items() if _is_float(v) and k not in TANGENT_CHANNELS}
        tel_i = {**{k: v for k, v in tel.items() if not _is_float(v)}, "end": ends}
        return ((_pick(floats, s_diff), {k: tel[k] for k in TANGENT_CHANNELS}),
                (ints, tel_i, _pick(floats, s_diff, False), tel_f))

    def one(pf, pi, sf, si, stops, tp_k, ts_k):
        pd, pc = _pick(pf, p_diff), _pick(pf, p_diff, False)
        sd, sc = _pick(sf, s_diff), _pick(sf, s_diff, False)
        (sd1, tel_d), tangent, (si1, tel_i, sc1, tel_f) = jax.jvp(
            lambda a, b: f(a, pc, pi, b, sc, si, stops), (pd, sd), (tp_k, ts_k), has_aux=True)
        return (_unpick(s_diff, sd1, sc1), {**tel_f, **tel_d}), tangent, (si1, tel_i)

    # on disk by a key computed without tracing (lemsim.jitcache): a warm ``lemsim sensitivity``
    # does not trace the pushed-forward loop again (≈ 10 s)
    return jitcache.jit(jax.vmap(one, in_axes=(None, None, None, None, None, 0, 0), out_axes=(None, 0, None)),
                        name="lemsim.analysis.sensitivity.jvp_chunk",
                        static=(frames_per_record, records_per_chunk, str(p_def), p_mask, str(s_def), s_mask,
                                p_diff, s_diff))


def write(sens: Sensitivity, out_dir: Path, name: str) -> list[Path]:
    """sensitivity.json, sensitivity.txt (the table) and sensitivity.png (normalised bars)."""
    from lemsim.analysis.report import plt

    out_dir.mkdir(parents=True, exist_ok=True)
    files = [out_dir / "sensitivity.json", out_dir / "sensitivity.txt", out_dir / "sensitivity.png"]
    files[0].write_text(json.dumps(sens.to_dict(), indent=2, allow_nan=False) + "\n")
    files[1].write_text(f"lemsim sensitivity {name}: end reason {sens.end_reason} at {sens.end_time_s:.3f} s\n"
                        + sens.table())
    ok = [i for i in range(len(sens.figures)) if math.isfinite(sens.values[i])]
    flat = [sens.figures[i] for i in ok if np.all(sens.jacobian[i] == 0.0)]       # in the table, not drawn
    ok = [i for i in ok if sens.figures[i] not in flat] or ok[:1]
    fig, axes = plt.subplots(len(ok), 1, figsize=(8, 1.6 * len(ok) + 0.6), squeeze=False)
    for ax, i in zip(axes[:, 0], ok):
        ax.barh(sens.wrt, sens.jacobian[i], color="tab:blue")
        ax.set_title(f"d {sens.figures[i]} / d variable", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    if flat:
        fig.text(0.01, 0.0, "no dependence on these variables: " + ", ".join(flat), fontsize=7, va="top")
    fig.savefig(files[2], dpi=90, bbox_inches="tight")      # (long variable names as labels)
    plt.close(fig)
    return files
