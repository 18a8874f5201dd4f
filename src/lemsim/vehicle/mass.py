"""Mass properties of the LEM as functions of remaining propellant (stands in for sheet I).

The seed's sheets I-10/I-20 (mass properties) are not in the excerpt. This model builds the
vehicle from rigid parts — descent-stage structure, ascent-stage structure (crew and
equipment included), the four DPS tanks, the two APS tanks and the RCS propellant — each a
point mass at its centroid plus its own inertia about that centroid, composed by the parallel
axis theorem. Propellant tanks are solid spheres of the tank radius scaled by fill fraction
(the liquid's own inertia is the smaller term; slosh is not modelled).

Body axes B: origin on the thrust axis in the plane of the footpads (so the height of the
origin above level ground is the vehicle's altitude), +X along the thrust axis (up through the
top hatch), +Z forward (out of the windows), +Y to the crew's right.

Default masses from ../shared/REFERENCES.md [SP-4029] and [FP]: LM after DOI 15,150 kg with
DPS propellant 18,184.2 lb loaded; ascent stage at lift-off 10,776.6 lb of which APS
propellant ~5,238 lb and RCS ~633 lb (secondary figures). The split between structure and
propellant follows from these totals; centroids and gyration radii are estimates from the
public LM drawings (approximate, stated here so they can be dispersed).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from lemsim.numerics import dot3, ordered_sum
from lemsim.pytree import pytree_dataclass
from lemsim.units import LB

Array = jnp.ndarray

_DPS_TANK_YZ = np.array([[0.95, 0.95], [-0.95, 0.95], [0.95, -0.95], [-0.95, -0.95]])


@pytree_dataclass
class MassParams:
    """Rigid parts of the LEM. Positions in body axes (m) from the footpad-plane origin."""

    descent_dry_kg: Array           # descent stage without DPS propellant
    descent_dry_cg_m: Array         # (3,) centroid of the dry descent stage
    descent_dry_gyration_m: Array   # (3,) radii of gyration about the part's own centroid
    ascent_dry_kg: Array            # ascent stage with crew, without APS and RCS propellant
    ascent_dry_cg_m: Array          # (3,) centroid of the dry ascent stage with crew
    ascent_dry_gyration_m: Array    # (3,) its radii of gyration about its own centroid
    dps_tank_x_m: Array             # height of the four DPS tank centres
    dps_tank_yz_m: Array            # (4, 2) lateral positions of the four tanks
    dps_tank_radius_m: Array        # radius of each DPS tank (spheres)
    aps_tank_cg_m: Array            # (3,) centroid of the APS propellant (two tanks, combined)
    aps_tank_radius_m: Array        # radius of the APS propellant volume (sphere)
    rcs_tank_cg_m: Array            # (3,) centroid of the RCS propellant

    @classmethod
    def default(cls) -> "MassParams":
        f = lambda x: jnp.asarray(x, dtype=jnp.float64)
        ascent_total = 10_776.6 * LB
        aps_prop = 5_238.0 * LB
        rcs_prop = 633.0 * LB
        return cls(
            descent_dry_kg=f(15_150.0 - ascent_total - 18_184.2 * LB),
            descent_dry_cg_m=f([2.0, 0.0, 0.0]),
            descent_dry_gyration_m=f([1.6, 1.4, 1.4]),
            ascent_dry_kg=f(ascent_total - aps_prop - rcs_prop),
            ascent_dry_cg_m=f([4.9, 0.0, 0.15]),
            ascent_dry_gyration_m=f([1.1, 1.2, 1.2]),
            dps_tank_x_m=f(2.3),
            dps_tank_yz_m=f(_DPS_TANK_YZ),
            dps_tank_radius_m=f(0.65),
            aps_tank_cg_m=f([4.3, 0.0, -0.2]),
            aps_tank_radius_m=f(0.5),
            rcs_tank_cg_m=f([4.6, 0.0, 0.0]),
        )


@pytree_dataclass
class MassProperties:
    mass_kg: Array
    cg_m: Array          # (3,) body axes
    inertia_kgm2: Array  # (3, 3) about the CG, body axes


def _second_moment(r):
    """Inertia per unit mass of a point at r about the origin: |r|² E − r rᵀ."""
    return dot3(r, r) * jnp.eye(3) - r[:, None] * r[None, :]


@pytree_dataclass
class MassTable:
    """The mass model's five groups (descent structure, ascent structure, the four DPS tanks
    together, APS, RCS) reduced from :class:`MassParams`: each group's centroid and its inertia
    per unit mass about the body origin (own inertia plus |r|² E − r rᵀ). Depends on the
    parameters only; a frame builds it once for all its :func:`mass_properties` calls."""

    descent_dry_kg: Array
    ascent_dry_kg: Array
    centroid_m: Array            # (5, 3)
    unit_inertia_m2: Array       # (5, 3, 3)


def mass_table(p: MassParams) -> MassTable:
    """The five groups of :class:`MassTable` from the parts of ``p``."""
    eye = jnp.eye(3)
    tanks = [jnp.stack([p.dps_tank_x_m, p.dps_tank_yz_m[k, 0], p.dps_tank_yz_m[k, 1]]) for k in range(4)]
    centroids = [p.descent_dry_cg_m, p.ascent_dry_cg_m, 0.25 * ordered_sum(jnp.stack(tanks)),
                 p.aps_tank_cg_m, p.rcs_tank_cg_m]
    unit = [jnp.diag(p.descent_dry_gyration_m ** 2) + _second_moment(p.descent_dry_cg_m),
            jnp.diag(p.ascent_dry_gyration_m ** 2) + _second_moment(p.ascent_dry_cg_m),
            0.25 * ordered_sum(jnp.stack([_second_moment(r) for r in tanks])) + 0.4 * p.dps_tank_radius_m ** 2 * eye,
            0.4 * p.aps_tank_radius_m ** 2 * eye + _second_moment(p.aps_tank_cg_m),
            _second_moment(p.rcs_tank_cg_m)]
    return MassTable(descent_dry_kg=p.descent_dry_kg, ascent_dry_kg=p.ascent_dry_kg,
                     centroid_m=jnp.stack(centroids), unit_inertia_m2=jnp.stack(unit))


def _group_masses(tab: MassTable, dps_kg, aps_kg, rcs_kg, staged):
    keep_descent = 1.0 - staged
    return jnp.stack([keep_descent * tab.descent_dry_kg, tab.ascent_dry_kg,
                      keep_descent * jnp.maximum(dps_kg, 0.0), jnp.maximum(aps_kg, 0.0), jnp.maximum(rcs_kg, 0.0)])


def total_mass(p: MassParams | MassTable, dps_kg, aps_kg, rcs_kg, staged):
    """The mass of :func:`mass_properties` alone (the same sum, so the same value to the bit)."""
    tab = p if isinstance(p, MassTable) else mass_table(p)
    return ordered_sum(_group_masses(tab, dps_kg, aps_kg, rcs_kg, staged))


def mass_properties(p: MassParams | MassTable, dps_kg, aps_kg, rcs_kg, staged) -> MassProperties:
    """Mass, CG and inertia about the CG for the given propellant loads (sheet I stand-in).

    ``staged`` (0 or 1, an array leaf) removes the descent stage and its propellant. ``p`` is the
    parts (:class:`MassParams`) or their :class:`MassTable`, built once where a frame calls this
    several times.

    The nine rigid parts are composed as the table's five mass-weighted groups: mass, first moment
    and the inertia about the body origin are linear in the group masses, and the inertia about the
    CG follows by one parallel-axis shift, I_cg = I_O − M (|c|² E − c cᵀ) — the same sums as adding
    every part about the CG, in far fewer operations. Every sum is an ``ordered_sum``, so a batch
    rounds as its runs one by one.
    """
    tab = p if isinstance(p, MassTable) else mass_table(p)
    m = _group_masses(tab, dps_kg, aps_kg, rcs_kg, staged)
    mass = ordered_sum(m)
    cg = ordered_sum(m[:, None] * tab.centroid_m) / mass
    inertia_o = ordered_sum(m[:, None, None] * tab.unit_inertia_m2)
    return MassProperties(mass_kg=mass, cg_m=cg, inertia_kgm2=inertia_o - mass * _second_moment(cg))
