"""The derivative checked against the runs: ``lemsim sensitivity … --check``.

The Jacobian of ``analysis.sensitivity`` is the derivative at the nominal point. A linear
covariance uses it over the dispersions' spread, where a closed loop may not be linear: a switch
whose time has a kink at the nominal (the seed law's second exit from full throttle,
docs/performance.md) or a figure that curves. The check flies the nominal run and two single
runs per variable, at x ± h (h: the dispersion's σ with ``--dispersions``, else ``--step``),
and sets beside each derivative J the slopes of the runs:

    right R = (f(x + h) − f(x)) / h,   left L = (f(x) − f(x − h)) / h,   central C = (R + L) / 2

and flags, per figure and variable, where the derivative does not describe the runs over ±h:

* ``nonlinear``: |R − L| > tol · S, the one-sided slopes disagree (a kink or a strong curvature
  within ±h), S = max(|R|, |L|, |J|);
* ``differs``: |J − C| > tol · S, the derivative is not the runs' mean slope (both only where
  the disagreement over ±h, |R − L| h or |J − C| h, is also over ``SCATTER_MARGIN`` times the
  loop's scatter D, of which D is four samples);
* ``ends``: a run at x ± h ended otherwise than the nominal (no touchdown), its figures missing;
* ``scatter``: the closed loop's own scatter D (below) is over tol · S · h: single runs cannot
  tell the slope over ±h from the loop's response to any change, and the other flags are not
  given. Four more runs move every variable by ±10⁻⁶ h and ±2·10⁻⁶ h at once, changes whose
  linear effect is nil; D is their largest departure from the nominal figure. The LGC decides its
  phase switches on its 2-s cycle, so a change too small to matter otherwise can move a switch by
  a cycle (`descent`: 10⁻¹⁰ rad/s of initial body rate moves the vertical-descent
  switch by 2 s and the touchdown by 2.7 s, radar noise or not); there single runs step with
  the cycle, and a sweep of many runs (``benchmarks/sweep_slope.py``) or a Monte Carlo's fit
  (``benchmarks/lincov_vs_montecarlo.py``) is the check.

A figure that moves by less than ``FLAT`` of its own size over ±h is not flagged. Nothing here
differentiates: the runs are ``sim.run.run``'s, their figures ``sensitivity.figures``'.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

#: the flag threshold: a disagreement over this fraction of the slope's scale
TOLERANCE = 0.25
#: a figure moving by less than this fraction of its size (plus this absolute amount) over ±h is flat
FLAT = 1e-9
#: the scatter runs' move, a fraction of each step
SCATTER_STEP = 1e-6
#: the scatter runs: every variable moved by these multiples of SCATTER_STEP × its step
SCATTER_MOVES = (-1.0, 1.0, -2.0, 2.0)
#: a disagreement (in the figure's units over ±h) must also exceed this many times the scatter D
SCATTER_MARGIN = 4.0


@dataclasses.dataclass
class Check:
    wrt: list[str]
    figures: list[str]
    steps: np.ndarray             # (K,) h per variable
    values: np.ndarray            # (F,) the nominal run's figures
    minus: np.ndarray             # (F, K) figures at x − h
    plus: np.ndarray              # (F, K) figures at x + h
    jacobian: np.ndarray          # (F, K) the derivative
    flags: list[list[str]]        # (F, K) "" or a comma-separated set of nonlinear / differs / ends / scatter
    scatter: np.ndarray | None = None   # (F,) the loop's own scatter D
    tolerance: float = TOLERANCE

    @property
    def right(self) -> np.ndarray:
        return (self.plus - self.values[:, None]) / self.steps[None, :]

    @property
    def left(self) -> np.ndarray:
        return (self.values[:, None] - self.minus) / self.steps[None, :]

    @property
    def central(self) -> np.ndarray:
        return (self.plus - self.minus) / (2.0 * self.steps[None, :])

    def flagged(self) -> list[tuple[str, str, str]]:
        """(figure, variable, flags) of every flagged entry."""
        return [(f, w, self.flags[i][j]) for i, f in enumerate(self.figures) for j, w in enumerate(self.wrt)
                if self.flags[i][j]]

    def to_dict(self) -> dict:
        from lemsim.analysis.summary import jsonable

        return jsonable({"wrt": self.wrt, "figures": self.figures, "steps": self.steps, "values": self.values,
                         "minus": self.minus, "plus": self.plus, "jacobian": self.jacobian,
                         "central": self.central, "left": self.left, "right": self.right, "flags": self.flags,
                         "scatter": self.scatter, "tolerance": self.tolerance})

    def table(self) -> str:
        """One line per figure and variable: J, C, L, R and the flags."""
        from lemsim.analysis.summary import unit_of

        rows = [["figure", "variable", "step", "derivative", "central", "left", "right", "scatter D", "flags"]]
        c, lft, rgt = self.central, self.left, self.right
        d = self.scatter if self.scatter is not None else np.full(len(self.figures), np.nan)
        for i, f in enumerate(self.figures):
            if not math.isfinite(self.values[i]):
                continue
            for j, w in enumerate(self.wrt):
                rows.append([f"{f} [{unit_of(f)}]", w, f"{self.steps[j]:.4g}", f"{self.jacobian[i, j]:.6g}",
                             f"{c[i, j]:.6g}", f"{lft[i, j]:.6g}", f"{rgt[i, j]:.6g}", f"{d[i]:.3g}",
                             self.flags[i][j]])
        widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
        return "\n".join("  ".join(x.ljust(wd) for x, wd in zip(r, widths)).rstrip() for r in rows) + "\n"


def classify(values, minus, plus, jacobian, steps, tolerance: float = TOLERANCE, scatter=None) -> list[list[str]]:
    """The flags of each (figure, variable) from the runs' figures and the derivative (numpy;
    NaN in ``minus``/``plus`` where a run ended otherwise: ``ends``; ``scatter`` (F,) the loop's
    own scatter D, None: none)."""
    values, minus, plus = (np.asarray(x, dtype=float) for x in (values, minus, plus))
    scatter = np.zeros(values.shape) if scatter is None else np.asarray(scatter, dtype=float)
    jac, h = np.asarray(jacobian, dtype=float), np.asarray(steps, dtype=float)[None, :]
    right, left = (plus - values[:, None]) / h, (values[:, None] - minus) / h
    central = 0.5 * (right + left)
    out = []
    for i in range(values.shape[0]):
        row = []
        for j in range(h.shape[1]):
            if not math.isfinite(values[i]):
                row.append("")
                continue
            if not (math.isfinite(minus[i, j]) and math.isfinite(plus[i, j])):
                row.append("ends")
                continue
            scale = max(abs(right[i, j]), abs(left[i, j]), abs(jac[i, j]) if math.isfinite(jac[i, j]) else 0.0)
            if not abs(scatter[i]) <= tolerance * scale * h[0, j]:      # NaN: scatter too
                row.append("scatter")
                continue
            if scale * h[0, j] <= FLAT * (abs(values[i]) + 1.0):
                row.append("")
                continue
            f = []
            floor = max(tolerance * scale, SCATTER_MARGIN * scatter[i] / h[0, j])
            if abs(right[i, j] - left[i, j]) > floor:
                f.append("nonlinear")
            if not math.isfinite(jac[i, j]) or abs(jac[i, j] - central[i, j]) > floor:
                f.append("differs")
            row.append(",".join(f))
        out.append(row)
    return out


def moved(built, wrt, delta: float):
    """(params, state) of ``built`` with variable ``wrt`` (a ``sensitivity.Wrt``) moved by ``delta``."""
    from lemsim.analysis.sensitivity import with_variable

    return with_variable(built.params, built.state, wrt, lambda x: x + delta)


def run_figures(built, p, s) -> tuple[np.ndarray, str]:
    """The figure vector (``sensitivity.FIGURES``) of one single run from ``(p, s)``, and its end reason."""
    from lemsim.analysis import sensitivity as sens
    from lemsim.sim.run import run

    final, reason, tel = run(p, s, built.config)
    tel = {**tel, "dps.flow_kgps": np.zeros(len(tel["time_s"]))}      # (the derivative's only)
    idx, have = sens.figure_records(p, final, tel, reason)
    f = np.array(sens.figures(p, final, sens.pick_records(tel, idx), sens.record_constants(tel, idx, reason),
                              bool(have[sens.FIGURES.index("miss_m")])), dtype=float)
    f[~have] = np.nan                       # the figures the run has not, as the sensitivity leaves them
    return f, reason


def check(built, result, steps, progress=None, tolerance: float = TOLERANCE) -> Check:
    """Fly ``built`` at the nominal point, with every variable of ``result`` (a
    ``sensitivity.Sensitivity`` of ``built``) moved by ``SCATTER_MOVES`` × ``SCATTER_STEP`` of its
    step (the loop's scatter), and with each moved by ∓``steps[k]``; classify the derivative against the runs'
    slopes. A moved run that ends for another reason than the nominal run (touchdown, propellant
    out, end time) has no figures (``ends``)."""
    from lemsim.analysis import sensitivity as sens

    wrt = sens.parse_wrt(",".join(result.wrt), built.params, built.state)
    steps = np.asarray(steps, dtype=float)
    if steps.shape != (len(wrt),) or not np.all(np.isfinite(steps)) or np.any(steps <= 0.0):
        raise ValueError(f"check: one positive finite step per variable ({len(wrt)}), got {steps}")
    total = 2 * len(wrt) + 1 + len(SCATTER_MOVES)
    values, reason0 = run_figures(built, built.params, built.state)
    scatter = np.zeros_like(values)
    for n, sign in enumerate(SCATTER_MOVES):    # every variable moved by ≈ 1e-6 h: the loop's own scatter
        p, s = built.params, built.state
        for k, w in enumerate(wrt):
            p, s = sens.with_variable(p, s, w, lambda x, d=sign * SCATTER_STEP * steps[k]: x + d)
        f, reason = run_figures(built, p, s)
        scatter = np.maximum(scatter, np.abs(f - values) if reason == reason0 else np.inf)
        if progress is not None:
            progress(n + 1, total)
    minus = np.full((len(values), len(wrt)), np.nan)
    plus = np.full_like(minus, np.nan)
    for k, w in enumerate(wrt):
        for sign, dest in ((-1.0, minus), (1.0, plus)):
            f, reason = run_figures(built, *moved(built, w, sign * steps[k]))
            if reason == reason0:
                dest[:, k] = f
            if progress is not None:
                progress(2 * k + (sign > 0) + 2 + len(SCATTER_MOVES), total)
    return Check(wrt=list(result.wrt), figures=list(result.figures), steps=steps, values=values, minus=minus,
                 plus=plus, jacobian=np.asarray(result.jacobian, dtype=float),
                 flags=classify(values, minus, plus, result.jacobian, steps, tolerance, scatter), scatter=scatter,
                 tolerance=tolerance)


def write(c: Check, out_dir: Path, name: str) -> list[Path]:
    """check.json and check.txt."""
    out_dir.mkdir(parents=True, exist_ok=True)
    files = [out_dir / "check.json", out_dir / "check.txt"]
    files[0].write_text(json.dumps(c.to_dict(), indent=2, allow_nan=False) + "\n")
    n = len(c.flagged())
    files[1].write_text(f"lemsim sensitivity {name} --check: runs at ±step per variable, tolerance {c.tolerance}; "
                        f"{n} flagged\n" + c.table())
    return files
