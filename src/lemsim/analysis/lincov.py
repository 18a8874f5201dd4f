"""Linear covariance: the footprint (and every summary figure's mean and σ) predicted from the
whole-run Jacobian and the scenario's ``[dispersions]``, without sampling.

With y = f(x) the summary figures of a run and x the dispersed variables (independent draws,
mean μ, covariance Σ = diag(σ²)), the first-order prediction is

    E[y] ≈ f(μ),        Cov[y] ≈ J Σ Jᵀ,        J = ∂f/∂x at μ,

exact when f is linear in x whatever the distributions (only their first two moments enter).
J is ``analysis.sensitivity``'s forward-mode Jacobian through the closed-loop run, taken at the
dispersions' mean point (every variable at its mean; the others nominal).

The moments of each distribution (``sim.dispersions``):

- normal: the centre (``mean``, default the nominal) and σ;
- uniform on [a, b] (absolute, or the centre ± w): (a + b)/2 and (b − a)/√12;
- truncated normal (centre c, σ, α = (low − c)/σ, β = (high − c)/σ, Z = Φ(β) − Φ(α)): the
  exact moments of the truncated law, mean c + σ (φ(α) − φ(β))/Z and variance
  σ² [1 + (αφ(α) − βφ(β))/Z − ((φ(α) − φ(β))/Z)²];
- excluded, and listed in the outputs with the reason: Bernoulli switches and catalogue
  malfunctions (a failure is a jump, not a small perturbation: a derivative says nothing about
  it), the event table (``events.*``: an event fires on a frame, its time has a zero
  derivative almost everywhere) and a parameter that an event sets (its value is carried in the
  state's event slots, which the Jacobian does not follow), and a whole leaf of more than one
  dimension (the sensitivity's variables are scalars and vector elements). The runs' noise keys
  (sensor noise) are not in the linear model either.

The footprint: ``local_map_m`` (``analysis.montecarlo``) is linear in latitude and longitude,
so the touchdown point's east/north covariance on the map about (lat₀, lon₀) is T P T ᵀ with
T = diag(R cos lat₀, R)·π/180 over (longitude, latitude) — exact for the map, not a further
approximation.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from lemsim.sim import dispersions as disp

#: the figures of the footprint (rows of the Jacobian, ``analysis.sensitivity.FIGURES``)
LAT, LON = "touchdown_latitude_deg", "touchdown_longitude_deg"


@dataclasses.dataclass(frozen=True)
class Variable:
    """A dispersed scalar of the linear model: its name (as ``--wrt`` spells it and as the
    runs.parquet column without the ``params.`` prefix), the distribution and its moments."""

    table: str
    leaf: str
    element: int | None
    dist: str
    mean: float
    sigma: float

    @property
    def wrt(self) -> str:
        base = ("state." if self.table == "state" else "") + self.leaf
        return base if self.element is None else f"{base}[{self.element}]"

    @property
    def column(self) -> str:
        """The runs.parquet column of the drawn value."""
        return f"{self.table}.{self.leaf}" + ("" if self.element is None else f"[{self.element}]")


def _phi(x: float) -> float:
    return 0.0 if math.isinf(x) else math.exp(-0.5 * x * x) / math.sqrt(2.0 * math.pi)


def truncated_normal_moments(centre: float, sigma: float, low: float | None, high: float | None):
    """(mean, σ) of the normal (centre, σ) restricted to [low, high] (None: unbounded)."""
    a = -math.inf if low is None else (low - centre) / sigma
    b = math.inf if high is None else (high - centre) / sigma
    z = disp.truncation_mass(centre, sigma, low, high)
    if not z > 0.0:
        raise ValueError(f"the truncation [{low}, {high}] holds no probability of the normal ({centre}, {sigma})")
    d = (_phi(a) - _phi(b)) / z
    aphi = 0.0 if math.isinf(a) else a * _phi(a)
    bphi = 0.0 if math.isinf(b) else b * _phi(b)
    var = sigma * sigma * (1.0 + (aphi - bphi) / z - d * d)
    return centre + sigma * d, math.sqrt(max(var, 0.0))


def _moments(d: disp.Dispersion, nominal: np.ndarray, k: int | None):
    """(mean, σ) of element ``k`` (None: a scalar leaf) of ``d`` about ``nominal``."""
    def at(v):
        if v is None:
            return None
        a = np.asarray(v, float)
        return float(a if a.ndim == 0 or k is None else a[k])

    centre = float(nominal if k is None else nominal[k]) if d.mean is None else at(d.mean)
    if d.dist == "normal":
        return centre, at(d.sigma)
    if d.dist == "uniform":
        if d.half_width is not None:
            w = at(d.half_width)
            return centre, w / math.sqrt(3.0)
        lo, hi = at(d.low), at(d.high)
        return 0.5 * (lo + hi), (hi - lo) / math.sqrt(12.0)
    return truncated_normal_moments(centre, at(d.sigma), at(d.low), at(d.high))


def _event_slots(params) -> set[str]:
    table = getattr(params, "events", None)
    if table is None:
        return set()
    from lemsim.sim.events import is_crew_slot, parse_slot

    return {parse_slot(s)[0] for s in table.slots if not is_crew_slot(s)}


def variables(plan: disp.Plan) -> tuple[list[Variable], list[dict]]:
    """The plan's dispersions as scalar variables of the linear model and the excluded ones
    (``{"name", "dist", "reason"}``)."""
    from lemsim.sim.events import get_path

    slots = _event_slots(plan.params)
    out: list[Variable] = []
    excluded: list[dict] = []
    for e in plan.entries:
        if e.table == "malfunction":
            excluded.append({"name": e.name, "dist": "bernoulli", "reason": "a malfunction is a jump, not a "
                             "small perturbation"})
            continue
        if e.dist.dist == "bernoulli":
            excluded.append({"name": e.name, "dist": "bernoulli", "reason": "a switch is a jump, not a small "
                             "perturbation"})
            continue
        if e.table == "params" and e.leaf.startswith("events."):
            excluded.append({"name": e.name, "dist": e.dist.dist, "reason": "an event fires on a frame: the "
                             "derivative of its time or value is not followed"})
            continue
        if e.table == "params" and e.leaf in slots:
            excluded.append({"name": e.name, "dist": e.dist.dist, "reason": "an event sets it: its value is "
                             "carried in the state's event slots, which the Jacobian does not follow"})
            continue
        nominal = np.asarray(get_path(plan.params if e.table == "params" else plan.state, e.leaf), float)
        if e.element is None and nominal.ndim > 1:
            excluded.append({"name": e.name, "dist": e.dist.dist, "reason": f"a {nominal.shape} leaf: the "
                             "sensitivity takes scalars and vector elements only"})
            continue
        if e.element is not None:
            elements = [e.element]
        elif nominal.ndim == 0:
            elements = [None]
        else:
            elements = list(range(nominal.size))
        for k in elements:
            if e.element is not None:
                # an element's dist fields are scalars: take the element's nominal as a scalar leaf
                mean, sigma = _moments(e.dist, np.asarray(nominal[k]), None)
            else:
                mean, sigma = _moments(e.dist, nominal, k)
            out.append(Variable(e.table, e.leaf, k, e.dist.dist, mean, sigma))
    return out, excluded                  # (each value once: ``dispersions.check`` refuses a second)


def all_gaussian_like(plan: disp.Plan) -> bool:
    """Every dispersion is normal, truncated normal or uniform (nothing excluded), and there is
    at least one: ``lemsim montecarlo`` then adds the linear covariance without being asked."""
    try:
        got, excluded = variables(plan)
    except Exception:  # noqa: BLE001  (a refused plan: not automatic)
        return False
    return bool(got) and not excluded


def one_variable(built, wrt: str):
    """(``built`` at the dispersions' mean, the dispersed variable named ``wrt``): the point and the
    σ a one-variable look inside the run works with (benchmarks/sweep_track.py, jet_track.py)."""
    from lemsim.sim.scenario import ScenarioError

    variables_, _ = variables(disp.plan(built))
    chosen = [v for v in variables_ if v.wrt == wrt]
    if not chosen:
        raise ScenarioError(f"--wrt: no dispersed variable {wrt!r}; the scenario has {[v.wrt for v in variables_]}")
    return at_mean(built, variables_), chosen[0]


def at_mean(built, variables_: list[Variable]):
    """``built`` with every variable at its mean (the point the Jacobian is taken at)."""
    from lemsim.analysis.sensitivity import with_variable

    p, s = built.params, built.state
    for v in variables_:
        p, s = with_variable(p, s, v, lambda _, mean=v.mean: mean)
    return dataclasses.replace(built, params=p, state=s)


@dataclasses.dataclass
class LinCov:
    variables: list[Variable]
    excluded: list[dict]
    figures: list[str]
    mean: np.ndarray              # (F,) f(μ)
    jacobian: np.ndarray          # (F, K) at μ
    covariance: np.ndarray        # (F, F) J Σ Jᵀ
    end_reason: str
    end_time_s: float
    noise: str

    @property
    def sigma(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))

    def figure(self, name: str) -> tuple[float, float]:
        i = self.figures.index(name)
        return float(self.mean[i]), float(self.sigma[i])

    def footprint(self, lat0_deg: float, lon0_deg: float, radius_m: float):
        """(mean east/north (2,), covariance (2, 2)) of the touchdown point on ``local_map_m``'s
        map about (lat0, lon0); None when the run at the mean point did not touch down."""
        from lemsim.analysis.montecarlo import local_map_m

        i, j = self.figures.index(LON), self.figures.index(LAT)
        if not (np.isfinite(self.mean[[i, j]]).all() and np.isfinite(self.covariance[np.ix_([i, j], [i, j])]).all()):
            return None
        e, n = local_map_m(self.mean[j], self.mean[i], lat0_deg, lon0_deg, radius_m)
        t = np.diag([radius_m * math.cos(math.radians(lat0_deg)), radius_m]) * (math.pi / 180.0)
        cov = t @ self.covariance[np.ix_([i, j], [i, j])] @ t.T
        return np.array([float(e), float(n)]), cov

    def to_dict(self, reference: tuple[float, float] | None = None, radius_m: float | None = None) -> dict:
        from lemsim.analysis.summary import jsonable

        ok = [k for k in range(len(self.figures)) if np.isfinite(self.mean[k]) and np.isfinite(self.jacobian[k]).all()]
        names = [self.figures[k] for k in ok]
        out = {
            "method": "first order: mean f(mu), covariance J Sigma J^T, J the whole-run Jacobian at the "
                      "dispersions' mean point (lemsim.analysis.lincov)",
            "variables": [{"name": v.column, "wrt": v.wrt, "dist": v.dist, "mean": v.mean, "sigma": v.sigma}
                          for v in self.variables],
            "excluded": self.excluded,
            "not_modelled": ["the runs' noise keys (sensor noise)"] if self.noise == "per-run" else [],
            "end_reason_at_mean": self.end_reason, "end_time_at_mean_s": self.end_time_s,
            "figures": names,
            "mean": {f: float(self.mean[k]) for f, k in zip(names, ok)},
            "sigma": {f: float(self.sigma[k]) for f, k in zip(names, ok)},
            "covariance": self.covariance[np.ix_(ok, ok)],
            "jacobian": self.jacobian[ok],
        }
        if reference is not None and radius_m is not None:
            fp = self.footprint(reference[0], reference[1], radius_m)
            if fp is not None:
                m, c = fp
                w, vec = np.linalg.eigh(c)
                major = vec[:, 1]
                out["footprint"] = {
                    "reference_latitude_deg": reference[0], "reference_longitude_deg": reference[1],
                    "radius_m": radius_m, "mean_east_m": m[0], "mean_north_m": m[1], "covariance_en_m2": c,
                    "sigma_east_m": math.sqrt(max(c[0, 0], 0.0)), "sigma_north_m": math.sqrt(max(c[1, 1], 0.0)),
                    "ellipse_3sigma_semi_major_m": 3.0 * math.sqrt(max(w[1], 0.0)),
                    "ellipse_3sigma_semi_minor_m": 3.0 * math.sqrt(max(w[0], 0.0)),
                    "ellipse_major_azimuth_deg": math.degrees(math.atan2(major[0], major[1])) % 180.0}
        return jsonable(out)


def lincov(built, progress=None, with_sensitivity: bool = False):
    """The linear-covariance prediction (``LinCov``) of ``built``'s Monte Carlo ([dispersions]);
    with ``with_sensitivity`` also the ``analysis.sensitivity.Sensitivity`` at the mean point.
    Refuses a scenario without a dispersion the linear model takes (``ScenarioError``)."""
    from lemsim.analysis import sensitivity as sens
    from lemsim.sim.scenario import ScenarioError

    plan = disp.plan(built)
    vs, excluded = variables(plan)
    if not vs:
        listed = ", ".join(x["name"] for x in excluded) or "none"
        raise ScenarioError("dispersions: no normal, truncated normal or uniform dispersion to linearise "
                            f"(excluded: {listed})")
    result = sens.sensitivity(at_mean(built, vs), ",".join(v.wrt for v in vs), progress=progress)
    if result.wrt != [v.wrt for v in vs]:           # parse_wrt's expansion must match ours, column by column
        raise RuntimeError(f"variables {result.wrt} differ from {[v.wrt for v in vs]}")
    sig = np.array([v.sigma for v in vs])
    jac = np.asarray(result.jacobian, float)
    js = jac * sig[None, :]
    with np.errstate(invalid="ignore"):
        cov = js @ js.T
    lc = LinCov(variables=vs, excluded=excluded, figures=list(result.figures), mean=np.asarray(result.values, float),
                jacobian=jac, covariance=cov, end_reason=result.end_reason, end_time_s=result.end_time_s,
                noise=plan.noise)
    return (lc, result) if with_sensitivity else lc


def reference_of(built, rows=None) -> tuple[float, float] | None:
    """The map's centre: the scenario's target site, else the mean sampled touchdown point (as
    the Monte Carlo report's footprint), else None."""
    from lemsim.sim.scenario import _site_latlon_deg

    site = _site_latlon_deg(built.scenario)
    if site is not None:
        return site
    if rows:
        from lemsim.analysis.montecarlo import column

        lat, lon = column(rows, LAT), column(rows, LON)       # (a latitude of 0.0 is one)
        ok = np.isfinite(lat) & np.isfinite(lon)
        if ok.any():
            return float(lat[ok].mean()), float(lon[ok].mean())
    return None


def write(lc: LinCov, path: Path, reference=None, radius_m=None) -> Path:
    """lincov.json (``LinCov.to_dict``)."""
    path.write_text(json.dumps(lc.to_dict(reference, radius_m), indent=2, allow_nan=False) + "\n")
    return path
