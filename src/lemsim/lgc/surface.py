"""The LGC from touchdown to lift-off: the end of the descent program and program 2's pre-launch.

Loaded for a whole LEM mission in one run (``LgcParams.surface``; None: not loaded, and nothing
here is traced). The seed has no sheet for the surface stay; this is the flown sequence
(Apollo 11: P68 landing confirmation at touchdown, the surface state vector, P57 alignments,
then P12 with the CSM state vector uplinked before lift-off) reduced to what the simulator's
programs need. Ids ``SFC-n`` are this project's labels (docs/equations.md).

* (SFC-1) landing confirmation: the descent program ends at the first 2-s cycle with its phase
  at touchdown (the crew's ENGINE STOP after the contact light, ``lgc/descent.py``); the LGC's
  running program (``LgcState.program``) becomes 2, the ascent.
* (SFC-2) the surface state vector: the LGC's position at that cycle put on its site radius
  R*_M along its own vertical, r_S = R*_M r̂, and the velocity of a point fixed to the Moon,
  v = ω_M × r_S (the LGC's Moon model). The landing site of the ascent is r_S in selenographic
  axes, s_from_m(t) r_S (the LGC's Moon model; P68 stored the same).
* (SFC-3) program 2's pre-launch (``lgc/ascent_prelaunch.py``, N-PL1 … N-PL11) at once, from
  the LGC's CSM state vector (its pad load, propagated by N-PL5 to the time of each computation
  — for the Kepler CSM of ``vehicle/csm.py`` the CSM's own state at that time) and the landed
  site of SFC-2: the direct launch window, the lift-off at its centre not before
  t_touchdown + ``stay_s`` (and not before the pad-loaded earliest lift-off), T_I and the ascent
  REFSMMAT. The lift-off and T_I go into the ascent program's erasable exactly as
  :func:`lemsim.lgc.ascent_prelaunch.program2_prelaunch` puts them; program 2 lifts off at the
  first cycle at or after that time (``computer._ascent_cycle``) and program 3 starts by itself
  after the mode-(a) cut-off.
* (SFC-4, ``computer._lgc_cycle``) from then until lift-off — and for program 2 started on the
  pad — the state vector is the site turning with the Moon (each cycle the last position turned
  by the Moon's rotation over the cycle, v = ω_M × r), not dead-reckoned from the PIPAs: the
  inertial vertical channel diverges with a time constant √(R/2g) ≈ 730 s (two hours on the pad
  left the LGC 30 km below the surface). And the DAP's attitude command is the attitude the LGC
  reads each cycle, the LEM as it stands: it rests on its gear and turns with the Moon, and an
  inertial hold fired against the ground until the RCS was empty.

Pure jnp, no Python branch on a traced value (``lax.cond`` on the confirmation); jit- and
vmap-safe.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from lemsim.lgc import ascent_prelaunch as pre
from lemsim.lgc import descent as dg
from lemsim.lgc.navigation import lgc_gravity
from lemsim.pytree import pytree_dataclass, replace
from lemsim.world.moon import moon_omega_m, s_from_m_at

Array = jnp.ndarray

PROGRAM_DESCENT, PROGRAM_ASCENT = 0.0, 2.0


def _f(x):
    return jnp.asarray(x, dtype=jnp.float64)


@pytree_dataclass
class SurfaceParams:
    """Pad loads of the surface sequence (array leaves). ``stay_s``: the shortest surface stay,
    touchdown to lift-off (the pre-launch plans the lift-off at the first launch-window centre
    after it; Apollo 11 stayed 21 h 36 min)."""

    stay_s: Array

    @classmethod
    def default(cls, stay_s=3600.0) -> "SurfaceParams":
        return cls(stay_s=_f(stay_s))


def surface_state_vector(lp, position_m, t_s):
    """(SFC-2) The LGC's surface state vector from its navigated position: (r_S, v_S, the site in
    selenographic axes), ``lp`` an ``LgcParams``."""
    r_hat = position_m / jnp.linalg.norm(position_m)
    r_s = lp.nav.site_radius_m * r_hat
    v_s = jnp.cross(moon_omega_m(lp.moon), r_s)
    return r_s, v_s, s_from_m_at(lp.moon, t_s) @ r_s


def landing_prelaunch(lp, site_s, t_s) -> pre.PrelaunchResult:
    """(SFC-3) Program 2's pre-launch computations from the landed site ``site_s``
    (selenographic) at time ``t_s``: the window scanned from max(pad earliest, t + stay)."""
    pa = lp.ascent
    pp = replace(pa.prelaunch, earliest_liftoff_s=jnp.maximum(pa.prelaunch.earliest_liftoff_s,
                                                              t_s + lp.surface.stay_s))
    return pre.prelaunch(pp, pa.csm_position_m, pa.csm_velocity_mps, pa.csm_epoch_s, site_s, lp.moon,
                         lp.nav.site_radius_m + pa.target_altitude_m, lp.nav.site_radius_m, lp.nav.mu_m3ps2)


def surface_cycle(lp, ls, t_s, body_from_m_est):
    """The surface sequence's work in a 2-s cycle (after the ascent cycle): at landing
    confirmation (SFC-1) the program switch, the surface state vector (SFC-2), the pre-launch
    (SFC-3) and the attitude hold. ``lp``/``ls`` the LGC's ``LgcParams``/``LgcState``."""
    confirm = (ls.program == PROGRAM_DESCENT) & (ls.guidance.phase == dg.PHASE_TOUCHDOWN)

    def go(x):
        r_s, v_s, site_s = surface_state_vector(lp, x.nav.position_m, t_s)
        nav = replace(x.nav, position_m=r_s, velocity_mps=v_s, gravity_mps2=lgc_gravity(lp.nav, r_s))
        x = replace(x, nav=nav, program=_f(PROGRAM_ASCENT), att_cmd_body_from_m=body_from_m_est,
                    engine_on=_f(0.0), throttle_cmd=_f(0.0))
        return pre.program2_prelaunch(lp, x, landing_prelaunch(lp, site_s, t_s))

    return jax.lax.cond(confirm, go, lambda x: x, ls)
