"""Sensitivities: the whole-run Jacobian (forward mode through the chunked scan) against
central finite differences of single runs, on a short powered hop to touchdown."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from mc_scenarios import hop  # noqa: E402

from lemsim.analysis import sensitivity as sens  # noqa: E402
from lemsim.analysis.summary import summarize  # noqa: E402
from lemsim.sim import scenario  # noqa: E402
from lemsim.world import moon  # noqa: E402
from lemsim.sim.run import run  # noqa: E402

#: (variable, finite-difference step): small enough that the contact stays in its frame
STEPS = [("sequencer.throttle[0]", 1e-6), ("state.lem.velocity_mps[0]", 1e-5), ("state.lem.velocity_mps[2]", 1e-5),
         ("mass.descent_dry_kg", 1e-3), ("propulsion.dps_exhaust_velocity_mps", 1e-2)]
CHECKED = ["touchdown_time_s", "touchdown_latitude_deg", "touchdown_longitude_deg", "touchdown_vertical_speed_mps",
           "touchdown_horizontal_speed_mps", "dps_propellant_left_kg"]
#: the propellant's derivative is that of the record moving with the contact (checked below), not
#: a small step's, which keeps the contact in its record
PATHWISE = CHECKED[:-1]


def _figures(built, name, delta):
    """Summary figures (from the telemetry and the touchdown record) of a single run with the
    variable moved by ``delta``."""
    from lemsim.analysis.derivative_check import moved

    p, s = moved(built, sens.parse_wrt(name, built.params, built.state)[0], delta)
    final, reason, tel = run(p, s, built.config)
    assert reason == "touchdown"
    summary = summarize("hop", built.scenario.epoch_utc, reason, tel, p, final)
    return np.array([summary[f] for f in CHECKED])


@pytest.fixture(scope="module")
def hop_jacobian():
    built = scenario.build(scenario.parse(hop()))
    return built, sens.sensitivity(built, ",".join(n for n, _ in STEPS))


def test_whole_run_jacobian_matches_finite_differences(hop_jacobian):
    built, result = hop_jacobian
    assert result.end_reason == "touchdown" and result.wrt == [n for n, _ in STEPS]
    base = _figures(built, STEPS[0][0], 0.0)
    # the nominal figures are the single run's
    all_rows = [result.figures.index(f) for f in CHECKED]
    assert np.allclose(result.values[all_rows], base, rtol=1e-12, atol=1e-12), (result.values[all_rows], base)
    rows = [result.figures.index(f) for f in PATHWISE]
    for j, (name, h) in enumerate(STEPS):
        fd = ((_figures(built, name, h) - _figures(built, name, -h)) / (2.0 * h))[:len(PATHWISE)]
        jac = result.jacobian[rows, j]
        scale = np.maximum(np.abs(fd), 1e-3 * np.max(np.abs(fd)) + 1e-12)
        assert np.all(np.abs(jac - fd) <= 2e-3 * scale), (name, PATHWISE, jac, fd)
    # the touchdown time moves with the throttle: a larger throttle lands later (soft hop)
    assert result.jacobian[rows[0], 0] > 0.0


@pytest.mark.parametrize("name,span", [("state.lem.velocity_mps[0]", 0.2), ("mass.descent_dry_kg", 500.0)])
def test_the_propellants_derivative_is_the_mean_slope_as_the_touchdown_record_moves(hop_jacobian, name, span):
    """The propellant left is that of the first record after the contact, and the hop's engine
    burns on at a fixed throttle: a run's figure is a staircase in the variable, each step a
    record (0.1 s of burn), whose mean slope is −ṁ dt_td/dθ (a Monte Carlo's sample sees the mean).
    The least-squares slope of 21 runs over a span that moves the contact by several records
    against the Jacobian; a small step's finite difference (held record) gives 0 for both."""
    built, result = hop_jacobian
    j, row = result.wrt.index(name), result.figures.index("dps_propellant_left_kg")
    t_row = result.figures.index("touchdown_time_s")
    deltas = np.linspace(-span / 2, span / 2, 21)
    runs = np.array([_figures(built, name, d) for d in deltas])
    t_td, prop = runs[:, 0], runs[:, -1]
    assert np.ptp(t_td) > 0.5                                        # five records or more
    slope = np.polyfit(deltas, prop, 1)[0]
    assert abs(result.jacobian[row, j] - slope) <= 0.08 * abs(slope), (result.jacobian[row, j], slope)
    # the mean slope is the flow times the contact's shift (the Jacobian's own touchdown row)
    flow = 0.5 * float(built.params.propulsion.dps_rated_thrust_n) / float(
        built.params.propulsion.dps_exhaust_velocity_mps)
    assert result.jacobian[row, j] == pytest.approx(-flow * result.jacobian[t_row, j], rel=1e-6)


def test_the_check_classifies_analytic_functions():
    """``derivative_check.classify`` on functions whose slopes are known: a line and a smooth
    curve over a small step (no flag), |x| at its vertex (one-sided slopes −1 and +1: nonlinear,
    and a derivative of 1 is not the mean slope 0: differs), x² over a step as large as the point
    (nonlinear, but the derivative is the central slope), a wrong derivative (differs), a run that
    ended otherwise (ends) and a figure that does not move (no flag)."""
    from lemsim.analysis.derivative_check import classify

    x0, h = np.array([2.0, 0.0, 1.0, 2.0, 2.0, 5.0]), np.array([1e-3, 0.1, 1.0, 1e-3, 1e-3, 1e-3])
    cases = [  # (f, derivative at x0)
        (lambda x: 3.0 * x + 1.0, lambda x: 3.0),
        (np.abs, lambda x: 1.0),
        (lambda x: x ** 2, lambda x: 2.0 * x),
        (np.sin, lambda x: 2.0 * np.cos(x)),      # a derivative twice the true one
        (np.exp, lambda x: np.exp(x)),            # its + run ends: NaN
        (lambda x: 0.0 * x + 7.0, lambda x: 0.0),
    ]
    n = len(cases)
    values = np.array([f(x0[k]) for k, (f, _) in enumerate(cases)])
    minus = np.full((n, n), np.nan)
    plus = np.full((n, n), np.nan)
    jac = np.zeros((n, n))
    for k, (f, d) in enumerate(cases):        # figure k depends on variable k only
        for j in range(n):
            minus[k, j] = f(x0[k] - (h[j] if j == k else 0.0))
            plus[k, j] = f(x0[k] + (h[j] if j == k else 0.0))
        jac[k, k] = d(x0[k])
    plus[4, 4] = np.nan
    flags = classify(values, minus, plus, jac, h)
    assert [flags[k][k] for k in range(n)] == ["", "nonlinear,differs", "nonlinear", "differs", "ends", ""]
    assert all(flags[i][j] == "" for i in range(n) for j in range(n) if i != j and j != 4)
    # the loop's own scatter: 1.0 on the line, over a quarter of its ±h response (3e-3), hides its slopes
    scattered = classify(values, minus, plus, jac, h, scatter=[1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert [scattered[k][k] for k in range(n)] == ["scatter", "nonlinear,differs", "nonlinear", "differs", "ends", ""]


def test_the_check_sets_the_runs_slopes_beside_the_derivative(hop_jacobian):
    """``lemsim sensitivity --check`` on the hop: with the small steps of the finite-difference
    test the derivative describes the runs (no flag on the pathwise figures), and the runs'
    slopes are the finite differences of the summary figures (another path to the figures); the
    propellant left, whose derivative is the mean slope of a staircase in records, is flagged
    where a step keeps the contact in its record (the runs move it by nothing) and not over a
    span of several records; a Jacobian twice the true one is flagged. The hop has no scatter of
    its own: its runs at ±1e-6 of the steps move the figures by their linear response."""
    from lemsim.analysis import derivative_check as dcheck

    built, result = hop_jacobian
    c = dcheck.check(built, result, np.array([h for _, h in STEPS]))
    rows = [result.figures.index(f) for f in PATHWISE]
    linear = np.abs(c.jacobian) @ (dcheck.SCATTER_STEP * c.steps)
    # and the runs' rounding: the position, 1.7e6 m from the Moon's centre, is resolved to one ulp
    # (2.3e-10 m), which the contact's interpolation turns into ulp / ḣ of touchdown time and
    # ulp / R of latitude and longitude (four ulps)
    ulp = 4.0 * np.spacing(moon.RADIUS_M)
    v_down = abs(c.values[result.figures.index("touchdown_vertical_speed_mps")])
    rounding = 1e-12 * (1.0 + np.abs(c.values[rows]))
    rounding[:3] += [ulp / v_down, math.degrees(ulp / moon.RADIUS_M), math.degrees(ulp / moon.RADIUS_M)]
    assert PATHWISE[:3] == ["touchdown_time_s", "touchdown_latitude_deg", "touchdown_longitude_deg"]
    assert np.all(c.scatter[rows] <= 2.0 * linear[rows] + rounding), (c.scatter, linear, rounding)
    assert all(c.flags[i][j] == "" for i in rows for j in range(len(STEPS))), c.table()
    name, h = STEPS[3]                                                   # mass.descent_dry_kg
    fd = (_figures(built, name, h) - _figures(built, name, -h)) / (2.0 * h)
    np.testing.assert_allclose(c.central[rows, 3], fd[:len(PATHWISE)], rtol=1e-9, atol=1e-12)
    prop = result.figures.index("dps_propellant_left_kg")
    # the velocities and the dry mass change no flow: a small step leaves the propellant as it is
    assert np.all(c.central[prop, 1:4] == 0.0) and all("differs" in f for f in c.flags[prop][1:4]), c.flags[prop]
    one = dataclasses.replace(result, wrt=[name], jacobian=result.jacobian[:, [3]], nominal=[result.nominal[3]])
    wide = dcheck.check(built, one, np.array([250.0]))                  # the contact moves by records
    assert "differs" not in wide.flags[prop][0], wide.table()
    doubled = dcheck.classify(c.values, c.minus, c.plus, 2.0 * c.jacobian, c.steps)
    assert all("differs" in doubled[i][j] for i in rows for j in range(len(STEPS))
               if abs(c.jacobian[i, j]) * c.steps[j] > 1e-6 * (abs(c.values[i]) + 1.0))


def test_an_unknown_variable_is_refused_with_the_nearest_names():
    built = scenario.build(scenario.parse(hop()))
    with pytest.raises(scenario.ScenarioError, match="did you mean 'propulsion.dps_lag_s'"):
        sens.parse_wrt("propulsion.dps_lag", built.params, built.state)
    assert [w.name for w in sens.parse_wrt("state.lem.velocity_mps", built.params, built.state)] == \
        [f"state.lem.velocity_mps[{k}]" for k in range(3)]


def _jax_nonzero(f, args, nz_in):
    """Which outputs of ``f`` JAX's own jvp gives a non-zero tangent when only the ``nz_in``
    inputs have one (the others closed over): a zero tangent is instantiated as a literal or a
    broadcast of the literal 0."""
    import jax
    from jax.extend.core import Literal

    diff = [a for a, m in zip(args, nz_in) if m]

    def tangent(*t):
        def g(*d):
            it = iter(d)
            return f(*[next(it) if m else a for a, m in zip(args, nz_in)])
        return jax.jvp(g, tuple(diff), t)[1]

    jaxpr = jax.make_jaxpr(tangent)(*diff).jaxpr
    out = []
    for v in jaxpr.outvars:
        if isinstance(v, Literal):
            out.append(False)
            continue
        eqn = next(e for e in jaxpr.eqns if v in e.outvars)
        out.append(not (eqn.primitive.name == "broadcast_in_dim" and isinstance(eqn.invars[0], Literal)))
    return out


def test_dependence_follows_jax_symbolic_zeros_through_control_flow():
    """``_dependence`` (which state leaves carry tangents) against JAX's own symbolic zeros on
    a function with a cond, a scan and a while loop whose carries couple one way, a floor and a
    comparison (no derivative) and a call."""
    import jax
    import jax.numpy as jnp

    def f(a, b, c, d):
        k = jnp.floor(a)                                      # no derivative
        flag = (b > 0.0).astype(jnp.float64)                  # no derivative
        e = jax.lax.cond(c > 0.0, lambda x: x[0] * 2.0, lambda x: x[1] + 0.0 * x[0], (b, c))  # both
        (u, w, z), _ = jax.lax.scan(lambda q, _: ((q[0] + 1.0, q[1] + q[0], q[2] + q[1]), None), (d, 0.0, 0.0),
                                    None, length=3)
        v = jax.lax.while_loop(lambda x: x[1] < 3, lambda x: (x[0] * a, x[1] + 1), (1.0, 0))[0]
        g = jax.jit(lambda x: jnp.sin(x) * k)(c)
        return k, flag, e, u, w, z, v, g, flag * d

    args = tuple(jnp.asarray(x) for x in (1.5, 2.0, 3.0, 4.0))
    jaxpr = jax.make_jaxpr(f)(*args).jaxpr
    for nz_in in ([True, False, False, False], [False, True, False, False], [False, False, True, False],
                  [False, False, False, True], [True, True, True, True]):
        got = sens._dependence(jaxpr, list(nz_in))
        assert got == _jax_nonzero(f, args, nz_in), nz_in
    # by hand: only d reaches u, w and z (z two carry hops away: the scan's fixed point), only a
    # reaches v
    assert sens._dependence(jaxpr, [False, False, False, True]) == [False, False, False, True, True, True, False,
                                                                     False, True]
    assert sens._dependence(jaxpr, [True, False, False, False]) == [False, False, False, False, False, False, True,
                                                                     False, False]


def test_the_final_orbits_apsides_have_the_two_body_derivative_in_a_coast():
    """A minute's coast under the spherical Moon (no engine, no jets): the final orbit's
    periapsis and apoapsis altitudes are the initial state's (two-body invariants), so their whole-
    run Jacobian w.r.t. the initial velocity and position is the gradient of the closed form
    r_p,a = a (1 ∓ e), a = 1/(2/r − v²/μ), e = √(1 − h²/(μ a)), taken here by central differences
    of NumPy's closed form; the run has no touchdown, ascent or rendezvous figures."""
    data = scenario.load("coast").model_dump(mode="json", exclude_none=True)
    data["run"]["duration_s"] = 60.0
    data.setdefault("world", {})["gravity"] = "spherical"
    built = scenario.build(scenario.parse(data))
    names = "state.lem.velocity_mps,state.lem.position_m[0]"
    res = sens.sensitivity(built, names)
    mu, radius = float(built.params.mu_m3ps2), float(built.params.terrain.reference_radius_m)

    def apsides(x):
        r, v = x[:3], x[3:]
        rn, v2 = np.linalg.norm(r), v @ v
        a = 1.0 / (2.0 / rn - v2 / mu)
        h = np.linalg.norm(np.cross(r, v))
        e = math.sqrt(1.0 - h * h / (mu * a))
        return np.array([a * (1.0 - e), a * (1.0 + e)]) - radius

    x0 = np.concatenate([np.asarray(built.state.lem.position_m), np.asarray(built.state.lem.velocity_mps)])
    rows = [res.figures.index("periapsis_altitude_m"), res.figures.index("apoapsis_altitude_m")]
    np.testing.assert_allclose(res.values[rows], apsides(x0), rtol=0, atol=1e-3)        # conserved to 1 mm
    for j, k in enumerate([3, 4, 5, 0]):
        h = 1e-4 if k >= 3 else 1e-1
        dx = np.zeros(6)
        dx[k] = h
        fd = (apsides(x0 + dx) - apsides(x0 - dx)) / (2.0 * h)
        np.testing.assert_allclose(res.jacobian[rows, j], fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd)))
    assert np.max(np.abs(res.jacobian[rows, :3])) > 100.0                  # s: metres of apsis per m/s
    have = np.isfinite(res.values)
    assert {f for f, ok in zip(res.figures, have) if ok} == {
        "dps_propellant_left_kg", "aps_propellant_left_kg", "rcs_propellant_left_kg",
        "periapsis_altitude_m", "apoapsis_altitude_m"}
