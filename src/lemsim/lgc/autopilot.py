"""The LGC digital autopilot (DAP): RCS attitude control, DPS trim, rate-of-descent mode.

The seed refers to a DAP model it does not include. This is an LM-style one built from the
physics and the public figures of ../shared/REFERENCES.md (16 jets of 100 lbf in four quads,
minimum impulse 14 ms, DPS trim ±6°). Ids ``DAP-n`` are this project's labels
(docs/equations.md). Every function is pure jnp with array-leaf switches: jit-, vmap- and
jacfwd-safe. The DAP runs every ``cycle_s`` (0.1 s, 10 Hz) and returns per-jet on-times for the
next cycle; the executive turns them into frame duties (``sim/step.py``, ``rcs_request_s``).

Attitude error (DAP-1). The LGC knows its attitude only through the CDU angles and the REFSMMAT
(it takes the platform to be exactly where the REFSMMAT says):
body_from_m_est = E(θ, ψ, φ)_CDU · REFSMMAT (:func:`lemsim.lgc.navigation.lgc_body_from_m`).
With the commanded attitude ``cmd`` (body_from_m), the error is the rotation vector e of

    body_from_cmd = body_from_m_est · cmdᵀ = exp(−[e×])       (frame rotation by e, body axes)

i.e. the body is the commanded frame turned by e; ė = ω − ω_cmd for small e.

Control axes and jet selection (DAP-2). Quads I–IV sit on the ±Y±Z diagonals
(``vehicle.propulsion._rcs_geometry``). A pair of jets with opposite forces is a pure couple
(r_i − r_j) × F_i, independent of the CG. The selection table is built from the geometry: for
each control axis a and sign s, every opposite-force pair whose couple is parallel to s·a. With
the LM's geometry each axis direction has exactly two such pairs:

* P (body X): the side jets — two pairs per direction, couple arm 3.34 m (× 445 N);
* U = (Y − Z)/√2 and V = (Y + Z)/√2: up/down jets of *diagonally opposite* quads (I & III for
  U, II & IV for V) — one pair per direction, couple arm 4.72 m; the U and V pairs use
  disjoint jets, so the three axes never share a jet (the LM's reason for U–V axes;
  ``uv_axes = 1``, default);
* Y, Z (``uv_axes = 0``): up/down jets of adjacent quads, two pairs per direction, arm 3.34 m;
  a jet may then be asked for by both axes and gets the longer of the two on-times
  (cross-coupling, documented).

The primary pair fires; a second pair (where the geometry has one) is added when ``four_jet``
(per axis) is 1, or replaces the primary when one of its jets is marked failed in
``jet_failed``. (With U–V axes a failed up/down jet leaves that direction without a pure couple:
switch ``uv_axes`` to 0.)

Phase plane per axis (DAP-3). α± = ((I⁻¹ τ±) · a): the angular acceleration of the selected
couples (inertia from the LGC's mass-model estimate). With the dead band DB, the rate limit
ω_max and a deceleration margin f_d, the target rate is the switching parabola

    ω_t = −sign(e) · min(ω_max, √(2 f_d α_dec (|e| − DB)))   for |e| > DB,   ω_t = 0 inside,

(α_dec the acceleration that slows the approach); the rate error Δω = ω_t − ė is nulled with
the jets of sign(Δω) for t = |Δω|/α (DAP-4) when |Δω| exceeds the rate dead band
max(``rate_deadband_radps``, ½ α t_min) (DAP-4a). A large
error is thus flown as accelerate at α → coast at ω_max → decelerate at f_d α along the
parabola into the dead band; inside it the residual rate (below the rate dead band) drifts to
an edge, where one short pulse turns it back: a limit cycle within ±DB.

Minimum impulse and cycle (DAP-4): an on-time is 0 or in [``min_impulse_s`` (14 ms), ``cycle_s``].
Minimum-impulse rate dead band (DAP-4a): the shortest pulse changes the rate by α t_min; fired on
a rate error |Δω| < ½ α t_min it leaves a larger one of the other sign, |Δω − α t_min| > |Δω|,
which the next cycle fires back: a rate limit cycle at the DAP's own frequency. So no pulse is
fired below ½ α t_min. For the LM with its descent stage α t_min ≤ 0.07 °/s, under the 0.1 °/s
rate dead band (unchanged); the light ascent stage has α ≈ 31–36 °/s², α t_min ≈ 0.43–0.50 °/s.

DPS trim (DAP-5, GTS-like). The trim gimbal is driven to point the thrust through the CG
*estimate* of the LGC's mass model (the exact inverse of ``propulsion.dps_thrust_direction``
for the pivot → estimated-CG line), limited to ±6°; the executive's gimbal drive moves it at 0.2°/s. A CG
estimate error leaves an offset torque that the jets take (and that :func:`dap_rate_estimate`
sees as a disturbance acceleration).

Rate estimate (DAP-6). The LGC derived rates from successive CDU readings: ω_meas =
rotation_vector(G_k G_{k−1}ᵀ)/Δt (the mean rate over the cycle), blended with the prediction
from the jets it fired, ω̂ ← ω̂ + α_cmd Δt + K_ω (ω_meas − ω̂ − ½ α_cmd Δt); the innovation also
feeds a slowly estimated disturbance acceleration (gain K_α).

APS offset torque feed-forward (DAP-8). The ascent stage has no gimbal: the APS thrust line is
fixed along body X through ``aps_position_m``, and the ascent stage's CG sits off it (its
structure, the APS tanks and crew are not on the X axis), so the APS applies a steady torque
τ_APS = (r_APS − r_CG) × F x̂ that the jets alone must hold. The DAP predicts it from its own
data — the pad-loaded APS thrust through the engine's build-up and tail-off as it commands the
APS (``lgc.computer.aps_thrust_model``: a first-order response whose time constant is the pad's
tail-off impulse over the thrust, the F·τ that N-47/N-51's cut-off compensation assumes; a
feed-forward of the bare on/off command left the tail-off's torque, 1.8 kN m for 0.2 s, to the
relay, a 0.8 °/s pitch transient at every cut-off) and its CG estimate — and feeds the
angular acceleration it causes along each control axis, d = (I⁻¹ τ_APS) · a, forward into the
phase plane: the jets make the rate change Δω − ½(1 + ρ) d Δt_cycle instead of Δω (ρ = |d|/α,
the fraction of the cycle the opposing couple needs; the ½(1 − ρ) part centres the saw-tooth of
a pulse at the start of each cycle against a torque that acts all through it), so the jets
cancel the torque as it acts instead of after the rate it has built and the attitude holds
still inside the dead band
(``aps_feedforward`` 1, default; 0: the plain phase plane, the estimator then learns the torque
as a disturbance). The rate estimate (DAP-6) adds the same prediction to the jets' acceleration.

Rate of descent (DAP-7, P66-like). Each click of the ROD switch changes the commanded altitude
rate by ±1 ft/s; the vertical thrust acceleration is g + (ḣ_cmd − ḣ)/τ_ROD (τ_ROD = 1.5 s, the
flown TAUROD — not in REFERENCES.md, a chosen default), and the throttle follows from the
mass estimate and the tilt of the thrust axis from the local vertical.

Derivative model (DAP-9; sensitivities only, every value unchanged). A relay hold has no useful
derivative: the switching parabola's slope is 0 inside the dead band and infinite at its edge, a
cycle that does not fire has on-time 0 whatever its error, and a pulse's derivative is applied
only on the cycles it fires. What the hold does on average is keep the mean attitude on the
command (the limit cycle moves with it, within the cycles it takes to fire). Forward-mode
sensitivities (``lemsim sensitivity``, ``lincov``) therefore take as each axis's signed on-time
derivative that of a linear controller acting every cycle, fired or not, δt = −(k_p δφ + k_r δė +
δd) Δt / ᾱ (ᾱ the mean of the two couples' accelerations, δd the feed-forward's derivative), and a
jet that does not fire the symmetric derivative of the couples, +½ δt on the + couple's jets and
−½ δt on the − couple's (the torque of δt either way; the executive's jet chain passes it through
zero on-time: ``sim/step.py``). Four choices make it the hold's (:func:`mean_on_time`,
:func:`body_deviation`, :func:`jets_through_zero` say why):

- the gains come from the sampled loop, not from runs: k_p = 0.64/Δt², k_r = 1.2/Δt
  (``tangent_attitude_gain_per_s2`` 64 /s², ``tangent_rate_gain_per_s`` 12 /s at the 0.1-s cycle;
  ω = 8 rad/s, ζ = 0.75). Per axis the loop is e′ = e + (ė + c u) Δt, ė′ = ė + u, u = −(k_p e +
  k_r ω̂) Δt with the rate estimate's own dynamics (DAP-6, K_ω, K_α), c the place of the pulse in
  the cycle (the attitude moves by c u Δt: c = ¾ for a pulse in the first of two 50-ms frames, ¼
  in the second); these gains give the least lag behind a command step at c = ¾ (an integrated
  lag of 0.20 s; 0.12 s in the closed loop of tests/test_autopilot.py) among those whose every
  mode decays at least as fast as the estimator's own (spectral radius ≤ 0.9 per cycle) for every c
  in (0, 1]. The relay's limit cycle moves with its command at once; the deadbeat law (1/Δt²,
  1/Δt) lags less at c = 1 but is unstable for c < 0.2 and rings in the closed loop. (Until
  session 19: ω = 1.5 rad/s, ζ = 0.8 — a lag of 1.1 s that the light ascent stage's relay does
  not have: its insertion periapsis's derivative was sixteen times the runs'.)
- the attitude term acts on δφ, the body-axis rotation of the attitude from the command that the
  error's change stands for (:func:`body_deviation`): through a large slew the rotation vector's
  change is that rotation turned by up to 90°.
- in a slew at the rate limit (the phase plane's target rate at ``max_rate_radps``) the relay's
  target does not depend on the error, so the attitude term is off there and the model holds the
  rate's derivative, as the relay holds the rate.
- δd includes the derivative of the rate estimate's disturbance (DAP-6): the relay holds the
  attitude at the dead band's edge whatever the torque, while a PD law alone would keep a steady
  error δα / k_p under a changed torque (a CG or thrust perturbation); cancelling the estimate's
  derivative, whose K_α loop converges on the torque's, leaves none.
"""

from __future__ import annotations

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np

from lemsim.numerics import matvec3, solve3
from lemsim.pgns.imu import rotation_vector
from lemsim.pytree import pytree_dataclass, replace
from lemsim.units import DEG, FT
from lemsim.vehicle import propulsion as prop

Array = jnp.ndarray

_S2 = 1.0 / math.sqrt(2.0)
#: control axes (rows, body components): P, U, V and P, Y, Z
AXES_UV = np.array([[1.0, 0.0, 0.0], [0.0, _S2, -_S2], [0.0, _S2, _S2]])
AXES_XYZ = np.eye(3)


def _f(x) -> Array:
    return jnp.asarray(x, dtype=jnp.float64)


def jet_selection(jet_position_m, jet_direction, axes, thrust_n=1.0, tol=1e-6):
    """DAP-2: the opposite-force jet pairs whose couple lies along ±each axis (host-side numpy).

    Returns ``(select, couple)``: ``select[a, s, k, j]`` = 1 when jet j belongs to pair k of axis
    a, sign s (0: +, 1: −); ``couple[a, s, k]`` the pair's torque (N m, body axes); a missing
    second pair is all zeros. Raises if an axis direction has no pure pair.
    """
    pos = np.asarray(jet_position_m, float)
    dirs = np.asarray(jet_direction, float)
    n = pos.shape[0]
    pairs = []
    for i, j in itertools.combinations(range(n), 2):
        if np.linalg.norm(dirs[i] + dirs[j]) < tol:
            tau = thrust_n * np.cross(pos[i] - pos[j], dirs[i])
            if np.linalg.norm(tau) > tol:
                pairs.append((i, j, tau))
    axes = np.asarray(axes, float)
    select = np.zeros((3, 2, 2, n))
    couple = np.zeros((3, 2, 2, 3))
    for a in range(3):
        for s, sign in enumerate((1.0, -1.0)):
            found = [(i, j, tau) for i, j, tau in pairs
                     if np.dot(tau / np.linalg.norm(tau), sign * axes[a]) > 1.0 - 1e-9]
            if not found:
                raise ValueError(f"jet geometry has no pure couple about axis {axes[a]} sign {sign:+.0f}")
            found.sort(key=lambda x: (x[0], x[1]))
            for k, (i, j, tau) in enumerate(found[:2]):
                select[a, s, k, i] = select[a, s, k, j] = 1.0
                couple[a, s, k] = tau
    return select, couple


#: the DAP's period (10 Hz): a run with the LGC has a whole number of frames to it (sim/scenario.py)
DAP_CYCLE_S = 0.1


@pytree_dataclass
class DapParams:
    """DAP constants and switches (SI)."""

    cycle_s: Array               # DAP period, 0.1 s (10 Hz)
    deadband_rad: Array          # attitude dead band, 0.3° (chosen: the LM's narrow dead band)
    max_rate_radps: Array        # rate limit, 5 °/s (chosen)
    rate_deadband_radps: Array   # no firing below this rate error, 0.1 °/s (chosen)
    decel_fraction: Array        # f_d of the switching parabola, 0.5 (chosen margin)
    min_impulse_s: Array         # 14 ms [LGC]
    uv_axes: Array               # 1: P, U, V control axes (default); 0: P, Y, Z
    four_jet: Array              # (3,) per axis: 1 = both pure pairs fire
    jet_failed: Array            # (16,) the DAP's knowledge of failed jets (1 = do not use)
    enabled: Array               # 1: attitude control on
    select_uv: Array             # (3, 2, 2, 16) jet selection, P U V
    couple_uv: Array             # (3, 2, 2, 3) pair torques (N m)
    select_xyz: Array            # (3, 2, 2, 16) jet selection, P Y Z
    couple_xyz: Array            # (3, 2, 2, 3)
    dps_pivot_m: Array           # (3,) DPS gimbal pivot (body), for the trim command
    dps_gimbal_limit_rad: Array  # ±6°
    trim_enabled: Array          # 1: the trim command follows the CG estimate
    rate_gain: Array             # K_ω of the rate estimate (DAP-6), 0.5
    disturbance_gain: Array      # K_α, 0.05
    rod_step_mps: Array          # ROD click, 1 ft/s
    rod_tau_s: Array             # τ_ROD, 1.5 s
    rod_max_rate_mps: Array      # |ḣ_cmd| limit, 30 ft/s (chosen)
    translation_select: Array    # (3, 2, 16) jets whose thrust is along +axis / −axis (body X, Y, Z)
    aps_position_m: Array        # (3,) APS thrust point (body), for the offset-torque feed-forward (DAP-8)
    aps_feedforward: Array       # 1: the predicted APS offset torque is fed forward (DAP-8)
    tangent_attitude_gain_per_s2: Array  # k_p of the derivative model (DAP-9), 0.64/Δt² = 64 /s²; changes no value
    tangent_rate_gain_per_s: Array       # k_r of the derivative model (DAP-9), 1.2/Δt = 12 /s; changes no value

    @classmethod
    def default(cls, propulsion: prop.PropulsionParams | None = None) -> "DapParams":
        pp = prop.PropulsionParams.default() if propulsion is None else propulsion
        pos = np.asarray(pp.rcs_jet_position_m)
        dirs = np.asarray(pp.rcs_jet_direction)
        thrust = float(pp.rcs_thrust_n)
        s_uv, c_uv = jet_selection(pos, dirs, AXES_UV, thrust)
        s_xyz, c_xyz = jet_selection(pos, dirs, AXES_XYZ, thrust)
        cycle = DAP_CYCLE_S
        return cls(
            cycle_s=_f(cycle), deadband_rad=_f(0.3 * DEG), max_rate_radps=_f(5.0 * DEG),
            rate_deadband_radps=_f(0.1 * DEG), decel_fraction=_f(0.5),
            min_impulse_s=_f(pp.rcs_min_pulse_s), uv_axes=_f(1.0), four_jet=jnp.zeros(3),
            jet_failed=jnp.zeros(16), enabled=_f(1.0),
            select_uv=_f(s_uv), couple_uv=_f(c_uv), select_xyz=_f(s_xyz), couple_xyz=_f(c_xyz),
            dps_pivot_m=_f(pp.dps_pivot_m), dps_gimbal_limit_rad=_f(pp.dps_gimbal_limit_rad),
            trim_enabled=_f(1.0), rate_gain=_f(0.5), disturbance_gain=_f(0.05),
            rod_step_mps=_f(1.0 * FT), rod_tau_s=_f(1.5), rod_max_rate_mps=_f(30.0 * FT),
            translation_select=_f(np.stack([np.stack([dirs[:, i] > 0.5, dirs[:, i] < -0.5]) for i in range(3)])),
            aps_position_m=_f(pp.aps_position_m), aps_feedforward=_f(1.0),
            tangent_attitude_gain_per_s2=_f(0.64 / cycle ** 2), tangent_rate_gain_per_s=_f(1.2 / cycle),
        )


@pytree_dataclass
class DapState:
    """DAP memory."""

    error_rad: Array             # (3,) attitude error rotation vector, body axes (last cycle)
    rate_error_radps: Array      # (3,)
    jet_on_times_s: Array        # (16,) last command
    torque_cmd_nm: Array         # (3,) cycle-mean torque the last command asked for
    prev_body_from_m: Array      # (3, 3) attitude at the last rate estimate
    omega_est_radps: Array       # (3,) rate estimate (DAP-6)
    disturbance_radps2: Array    # (3,) estimated unexplained angular acceleration
    cycles: Array                # cycle counter
    feedforward_nm: Array        # (3,) the APS offset torque fed forward at the last cycle (DAP-8)


def dap_initial(body_from_m, omega_radps=None) -> DapState:
    z3 = jnp.zeros(3)
    return DapState(error_rad=z3, rate_error_radps=z3, jet_on_times_s=jnp.zeros(16), torque_cmd_nm=z3,
                    prev_body_from_m=_f(body_from_m), omega_est_radps=z3 if omega_radps is None else _f(omega_radps),
                    disturbance_radps2=z3, cycles=_f(0.0), feedforward_nm=z3)


# --- DAP-1 … DAP-4 ----------------------------------------------------------------------------

def attitude_error(cmd_body_from_m, body_from_m_est):
    """DAP-1: rotation vector e (body axes) with body_from_m_est · cmdᵀ = exp(−[e×])."""
    return rotation_vector(body_from_m_est @ jnp.swapaxes(cmd_body_from_m, -1, -2))


def _tables(p: DapParams):
    uv = p.uv_axes > 0.5
    axes = jnp.where(uv, _f(AXES_UV), _f(AXES_XYZ))
    select = jnp.where(uv, p.select_uv, p.select_xyz)
    couple = jnp.where(uv, p.couple_uv, p.couple_xyz)
    return axes, select, couple


def pair_weights(p: DapParams, select):
    """(3, 2, 2) weights of the two pairs per axis direction: primary, plus the second when
    ``four_jet`` or when the primary has a failed jet (DAP-2)."""
    healthy = 1.0 - p.jet_failed                                       # (16,)
    n_jets = jnp.sum(select, -1)                                       # (3, 2, 2)
    n_ok = jnp.sum(select * healthy, -1)
    ok = (n_ok >= n_jets - 0.5).astype(jnp.float64)
    four = p.four_jet[:, None]
    w0 = ok[..., 0]
    w1 = ok[..., 1] * jnp.maximum(four, 1.0 - ok[..., 0])
    return jnp.stack([w0, w1], -1)


def jet_tables(p: DapParams):
    """(control axes (3, 3), jet selection (3, 2, 2, 16), the pairs' weights (3, 2, 2), the
    selected couples' torques (3, 2, 3)): what the DAP's cycle needs of its jet geometry and
    failure flags. Parameters only, so a frame forms them outside the DAP's conditional (where
    XLA lifts them out of the frame loop)."""
    axes, select, couple = _tables(p)
    w = pair_weights(p, select)
    return axes, select, w, jnp.sum(w[..., None] * couple, -2)


def control_accelerations(p: DapParams, inertia_kgm2, tables=None):
    """α± per control axis (3, 2): ((I⁻¹ τ±) · a) for + and − (both positive for sane geometry),
    and the (3, 2, 3) torques of the selected couples (``tables``: :func:`jet_tables` of ``p``)."""
    axes, _, _, tau = jet_tables(p) if tables is None else tables
    inv = jnp.stack([jnp.stack([solve3(inertia_kgm2, tau[a, s]) for s in range(2)]) for a in range(3)])
    acc = jnp.sum(inv * axes[:, None, :], -1)                          # (3, 2)
    return acc * jnp.array([1.0, -1.0]), tau


@jax.custom_jvp
def body_deviation(error):
    """DAP-9: the attitude error rotation vector e (3,) as a value; as a derivative, the body-axis
    rotation δφ of the LGC's attitude from the command that the change δe of e stands for,
    exp(−[(e + δe)×]) = exp(−[δφ×]) exp(−[e×]): δφ = J(e) δe, J(e) = I − (1 − cos θ)/θ² [e×]
    + (θ − sin θ)/θ³ [e×]² (θ = |e|; SO(3)'s left Jacobian at −e). Small errors: δφ = δe. Through a
    large slew (the yaw to face-up starts 180° away) δe is δφ turned by up to 90° and lengthened by
    up to π/2, so a derivative model acting on δe would push the attitude's derivative sideways."""
    return error


@body_deviation.defjvp
def _body_deviation_jvp(primals, tangents):
    (e,), (de,) = primals, tangents
    th2 = jnp.sum(e * e)
    small = th2 < 1e-8
    th2s = jnp.where(small, 1.0, th2)
    th = jnp.sqrt(th2s)
    a = jnp.where(small, 0.5 - th2 / 24.0, (1.0 - jnp.cos(th)) / th2s)
    b = jnp.where(small, 1.0 / 6.0 - th2 / 120.0, (th - jnp.sin(th)) / (th2s * th))
    exd = jnp.cross(e, de)
    return e, de - a * exd + b * jnp.cross(e, exd)


@jax.custom_jvp
def mean_on_time(on_time, error, rate_error, feedforward, acc, attitude_gain, rate_gain, cycle, tracking=1.0):
    """DAP-9: an axis's signed on-time as a value, with the derivative of a linear controller
    that acts every cycle, δt = −(k_p δe + k_r δė + δd) Δt / ᾱ, in place of the relay's.

    Exactly ``on_time`` in value: no run changes. The relay's own derivative is useless to
    sensitivities: a cycle that does not fire has on-time 0 and derivative 0 whatever its error,
    and one that fires nulls the rate error's derivative and holds it until the next pulse, so
    the attitude's derivative follows the command's only from pulse to pulse. With that, the hover's
    velocity-nulling loop (M-PD9, 0.5 /s through the attitude) was an underdamped oscillator in the
    derivative and the dispersed descent's linear-covariance touchdown tilt came out 23 times its
    Monte Carlo fit. A limit cycle moves with its command: the mean attitude follows it, as a linear
    controller's does; the module docstring says where the gains come from (the sampled loop).
    ``error``: the body-axis deviation from the command along the axis (:func:`body_deviation`);
    ``tracking`` 0 in a slew at the rate limit, where the relay's target rate does not depend on the
    error: the attitude term is off and the model holds the rate's derivative. ``feedforward``: the
    DAP-8 feed-forward plus the rate estimate's disturbance (only their derivative is used). ``acc``
    ᾱ 0 (no jets about the axis): 0."""
    del error, rate_error, feedforward, acc, attitude_gain, rate_gain, cycle, tracking
    return on_time


@mean_on_time.defjvp
def _mean_on_time_jvp(primals, tangents):
    t, _, _, _, acc, kp, kr, dt, track = primals
    _, de, dedot, dd, _, _, _, _, _ = tangents
    ok = acc > 0.0
    return t, jnp.where(ok, -(kp * track * de + kr * dedot + dd) * dt / jnp.where(ok, acc, 1.0), 0.0)


def phase_plane(p: DapParams, e, edot, acc_plus, acc_minus, feedforward_radps2=0.0, deviation=None,
                disturbance_radps2=0.0):
    """DAP-3/4/4a for one axis: (signed on-time, target rate). On-time > 0 fires the + couple;
    none below the rate dead band max(``rate_deadband_radps``, ½ α t_min) (DAP-4a).
    ``feedforward_radps2``: a known angular acceleration about the axis over the next cycle
    (DAP-8), which the jets cancel on top of the rate change. ``deviation``: the axis's
    :func:`body_deviation` (the derivative model's error, DAP-9; ``e`` when not given);
    ``disturbance_radps2``: the rate estimate's disturbance along the axis (DAP-6), whose derivative
    the derivative model cancels as the relay's hold does (DAP-9; no value uses it)."""
    ex = jnp.abs(e) - p.deadband_rad
    acc_dec = jnp.where(e > 0.0, acc_plus, acc_minus)
    v = jnp.sqrt(2.0 * p.decel_fraction * jnp.maximum(acc_dec, 1e-12) * jnp.maximum(ex, 0.0))
    w_t = jnp.where(ex > 0.0, -jnp.sign(e) * jnp.minimum(p.max_rate_radps, v), 0.0)
    # DAP-8: the jets fire at the start of the cycle, the disturbance d all through it; the pulse
    # that cancels d's rate change (t = ρ Δt, ρ = |d|/α) leaves the rate low for most of the cycle,
    # a mean of −½(1 − ρ) d Δt. Aiming the rate at the cycle's end at w_t + ½(1 − ρ) d Δt (the
    # steady saw-tooth then has the mean w_t): Δω = w_t − ė − ½(1 + ρ) d Δt.
    d = feedforward_radps2
    acc_opp = jnp.where(d > 0.0, acc_minus, acc_plus)
    rho = jnp.clip(jnp.abs(d) / jnp.maximum(acc_opp, 1e-12), 0.0, 1.0)
    dw = w_t - edot - 0.5 * (1.0 + rho) * d * p.cycle_s
    acc = jnp.where(dw > 0.0, acc_plus, acc_minus)
    t = jnp.abs(dw) / jnp.maximum(acc, 1e-12)
    # DAP-4a: a minimum pulse on a rate error under ½ α t_min would overshoot it
    fire = (jnp.abs(dw) > jnp.maximum(p.rate_deadband_radps, 0.5 * acc * p.min_impulse_s)) & (acc > 0.0)
    t = jnp.where(fire, jnp.clip(t, p.min_impulse_s, p.cycle_s), 0.0)
    slewing = (ex > 0.0) & (v >= p.max_rate_radps)
    t_signed = mean_on_time(jnp.sign(dw) * t, e if deviation is None else deviation, edot,
                            d + disturbance_radps2, 0.5 * (acc_plus + acc_minus),
                            p.tangent_attitude_gain_per_s2, p.tangent_rate_gain_per_s, p.cycle_s,
                            jnp.where(slewing, 0.0, 1.0))   # DAP-9
    return t_signed, w_t


def trim_command(p: DapParams, cg_est_m):
    """DAP-5: gimbal angles that point the thrust through the estimated CG, limited to ±6°.

    The exact inverse of ``propulsion.dps_thrust_direction`` u = (cos δy cos δz, cos δy sin δz,
    −sin δy) for u ∥ d = CG − pivot: δy = atan2(−d_z, √(d_x² + d_y²)), δz = atan2(d_y, d_x).
    """
    g = prop.gimbal_through(p.dps_pivot_m, cg_est_m)
    return jnp.clip(g, -p.dps_gimbal_limit_rad, p.dps_gimbal_limit_rad)


def aps_offset_torque(params: DapParams, cg_est_m, aps_thrust_n):
    """DAP-8: the APS torque the DAP predicts, (r_APS − r̂_CG) × F x̂ (N m, body axes), from its CG
    estimate and the APS thrust it assumes (0 when it does not command the APS)."""
    return jnp.cross(params.aps_position_m - _f(cg_est_m), _f(aps_thrust_n) * jnp.array([1.0, 0.0, 0.0]))


def dap_update(params: DapParams, state: DapState, attitude_cmd_body_from_m, body_from_m_est, omega_est,
               inertia_est_kgm2, cg_est_m, omega_cmd_body=None, aps_thrust_n=0.0, tables=None):
    """One DAP cycle (DAP-1 … DAP-5). Returns ``(state, jet_on_times_s (16,), gimbal_cmd_rad (2,))``.

    ``attitude_cmd_body_from_m``: the commanded attitude (e.g. guidance's body_from_g_cmd ·
    REFSMMAT); ``body_from_m_est``: the LGC's attitude (CDUs + REFSMMAT); ``omega_est``: body
    rates (the rate estimate, or true rates); ``inertia_est_kgm2``, ``cg_est_m``: the LGC's mass
    model estimate; ``omega_cmd_body``: commanded body rate (default 0); ``aps_thrust_n``: the APS
    thrust the LGC assumes while it commands the APS (0 otherwise), for the offset-torque
    feed-forward (DAP-8); ``tables``: :func:`jet_tables` of ``params`` when the caller has them.
    """
    p = params
    tables = jet_tables(p) if tables is None else tables
    w_cmd = jnp.zeros(3) if omega_cmd_body is None else _f(omega_cmd_body)
    e = attitude_error(attitude_cmd_body_from_m, body_from_m_est)
    edot = omega_est - w_cmd
    axes, select, w, _ = tables
    acc, tau = control_accelerations(p, inertia_est_kgm2, tables)
    e_ax = matvec3(axes, e)
    e_dev_ax = matvec3(axes, body_deviation(e))                     # DAP-9: derivative only
    dist_ax = matvec3(axes, state.disturbance_radps2)               # DAP-9: derivative only
    edot_ax = matvec3(axes, edot)
    on = p.enabled > 0.5
    tau_ff = aps_offset_torque(p, cg_est_m, aps_thrust_n) * (p.aps_feedforward > 0.5) * on
    d_ax = matvec3(axes, solve3(inertia_est_kgm2, tau_ff))
    t_signed = []
    for a in range(3):
        t_a, _ = phase_plane(p, e_ax[a], edot_ax[a], acc[a, 0], acc[a, 1], d_ax[a], e_dev_ax[a], dist_ax[a])
        t_signed.append(jnp.where(on, t_a, 0.0))
    t_signed = jnp.stack(t_signed)
    t_plus = jnp.maximum(t_signed, 0.0)
    t_minus = jnp.maximum(-t_signed, 0.0)
    jets = jnp.zeros(16)
    torque = jnp.zeros(3)
    uses = []
    for a in range(3):
        for s, t in ((0, t_plus[a]), (1, t_minus[a])):
            use = jnp.minimum(jnp.sum(w[a, s][:, None] * select[a, s], 0), 1.0)   # (16,) 0/1
            uses.append(use)
            jets = jnp.maximum(jets, t * use)
            torque = torque + tau[a, s] * t / p.cycle_s
    jets = jets_through_zero(jets, t_signed, jnp.stack(uses))                 # DAP-9
    jets = jets * (1.0 - p.jet_failed)
    gimbal = trim_command(p, cg_est_m)
    new = replace(state, error_rad=e, rate_error_radps=edot, jet_on_times_s=jets, torque_cmd_nm=torque,
                  cycles=state.cycles + 1.0, feedforward_nm=tau_ff)
    return new, jets, gimbal


def dap_rate_estimate(params: DapParams, state: DapState, body_from_m_meas, inertia_est_kgm2):
    """DAP-6: rate estimate from the attitude change over the last cycle and the jets fired.

    Call once per DAP cycle before :func:`dap_update`. Returns ``(state, omega_est)``.
    """
    p = params
    dt = p.cycle_s
    w_meas = rotation_vector(body_from_m_meas @ jnp.swapaxes(state.prev_body_from_m, -1, -2)) / dt
    a_cmd = solve3(inertia_est_kgm2, state.torque_cmd_nm + state.feedforward_nm) + state.disturbance_radps2
    innovation = w_meas - (state.omega_est_radps + 0.5 * a_cmd * dt)
    w_new = state.omega_est_radps + a_cmd * dt + p.rate_gain * innovation
    d_new = state.disturbance_radps2 + p.disturbance_gain * innovation / dt
    new = replace(state, prev_body_from_m=body_from_m_meas, omega_est_radps=w_new, disturbance_radps2=d_new)
    return new, w_new


@jax.custom_jvp
def jets_through_zero(jets, t_signed, uses):
    """DAP-9: the per-jet on-times (16,) as values; as derivatives, a jet that fires takes the
    derivative of its on-time, one that does not the symmetric derivative of the axes' signed
    on-times ``t_signed`` (3,), +½ δt_a on the jets of axis a's + couple and −½ δt_a on its −
    couple's (``uses`` (6, 16): the jets of (axis, +), (axis, −), …, 0/1). For a couple pair of
    opposite torques that is the torque of δt whichever couple would fire, and the jets'
    propellant cancels (a first-order change of a zero pulse uses none on average)."""
    del t_signed, uses
    return jets


@jets_through_zero.defjvp
def _jets_through_zero_jvp(primals, tangents):
    jets, t_signed, uses = primals
    djets, dt, _ = tangents
    half = 0.5 * jnp.stack([dt, -dt], axis=-1).reshape(-1)                # (6,) per (axis, side)
    sym = jnp.sum(half[:, None] * uses, 0)
    return jets, jnp.where(jets > 0.0, djets, sym)


def translation_jets(params: DapParams, ttca):
    """(16,) 1 for the jets a translation command fires: per body axis with ``ttca`` ±1, the jets
    whose thrust points that way (four along X, two along ±Y and ±Z: their torques cancel
    about the quad centre), less the jets the DAP knows failed."""
    plus = (ttca > 0.5).astype(jnp.float64)
    minus = (ttca < -0.5).astype(jnp.float64)
    sel = plus[:, None] * params.translation_select[:, 0] + minus[:, None] * params.translation_select[:, 1]
    return jnp.clip(jnp.sum(sel, 0), 0.0, 1.0) * (1.0 - params.jet_failed)


def jet_torque(params_prop: prop.PropulsionParams, cg_m, jet_on_times_s, cycle_s):
    """Cycle-mean torque (N m, body) of per-jet on-times (for tests and telemetry)."""
    duty = jnp.clip(jet_on_times_s / cycle_s, 0.0, 1.0)
    _, torque, _, _, _ = prop.forces_and_torques(params_prop, cg_m, 0.0, jnp.zeros(2), 0.0, duty, 0.0)
    return torque


# --- DAP-7: rate of descent (P66-like) ----------------------------------------------------------

@pytree_dataclass
class RodState:
    """Commanded altitude rate of the rate-of-descent mode (positive up)."""

    hdot_cmd_mps: Array
    clicks: Array


def rod_initial(hdot_now_mps) -> RodState:
    """Entering the ROD mode: the command starts at the present altitude rate."""
    return RodState(hdot_cmd_mps=_f(hdot_now_mps), clicks=_f(0.0))


def rod_update(params: DapParams, rod: RodState, clicks) -> RodState:
    """ROD switch: each click ±1 (up = less sink) changes ḣ_cmd by ±1 ft/s, limited."""
    c = _f(clicks)
    h = jnp.clip(rod.hdot_cmd_mps + c * params.rod_step_mps, -params.rod_max_rate_mps, params.rod_max_rate_mps)
    return RodState(hdot_cmd_mps=h, clicks=rod.clicks + c)


def rod_vertical_accel(params: DapParams, rod: RodState, hdot_est_mps, gravity_mps2):
    """Vertical thrust acceleration g + (ḣ_cmd − ḣ)/τ_ROD (``gravity_mps2`` the local |g|)."""
    return gravity_mps2 + (rod.hdot_cmd_mps - hdot_est_mps) / params.rod_tau_s


def rod_throttle(params: DapParams, rod: RodState, hdot_est_mps, gravity_mps2, mass_kg, cos_tilt,
                 rated_thrust_n):
    """Throttle fraction of rated thrust for the ROD mode: m a_v / (cos tilt · F_rated)."""
    a_v = rod_vertical_accel(params, rod, hdot_est_mps, gravity_mps2)
    return mass_kg * jnp.maximum(a_v, 0.0) / (jnp.maximum(cos_tilt, 0.1) * rated_thrust_n)


def dap_channels(state: DapState) -> dict:
    """Telemetry (``dap.*``)."""
    deg = 180.0 / math.pi
    out = {"dap.jets_commanded": jnp.sum(state.jet_on_times_s > 0.0).astype(jnp.float64)}
    for i, a in enumerate("xyz"):
        out[f"dap.error_{a}_deg"] = state.error_rad[i] * deg
        out[f"dap.rate_error_{a}_degps"] = state.rate_error_radps[i] * deg
    return out
