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


def _point(m, r):
    """Inertia of a point mass m at r about the origin."""
    return m * (dot3(r, r) * jnp.eye(3) - r[:, None] * r[None, :])


def mass_properties(p: MassParams, dps_kg, aps_kg, rcs_kg, staged) -> MassProperties:
    """Mass, CG and inertia about the CG for the given propellant loads (sheet I stand-in).

    ``staged`` (0 or 1, an array leaf) removes the descent stage and its propellant.
    """
    keep_descent = 1.0 - staged
    parts_m, parts_r, parts_i = [], [], []

    def add(m, r, own):
        parts_m.append(m)
        parts_r.append(r)
        parts_i.append(own)

    add(keep_descent * p.descent_dry_kg, p.descent_dry_cg_m,
        keep_descent * p.descent_dry_kg * jnp.diag(p.descent_dry_gyration_m ** 2))
    add(p.ascent_dry_kg, p.ascent_dry_cg_m,
        p.ascent_dry_kg * jnp.diag(p.ascent_dry_gyration_m ** 2))
    m_tank = keep_descent * jnp.maximum(dps_kg, 0.0) / 4.0
    for k in range(4):
        r = jnp.stack([p.dps_tank_x_m, p.dps_tank_yz_m[k, 0], p.dps_tank_yz_m[k, 1]])
        add(m_tank, r, 0.4 * m_tank * p.dps_tank_radius_m ** 2 * jnp.eye(3))
    m_aps = jnp.maximum(aps_kg, 0.0)
    add(m_aps, p.aps_tank_cg_m, 0.4 * m_aps * p.aps_tank_radius_m ** 2 * jnp.eye(3))
    m_rcs = jnp.maximum(rcs_kg, 0.0)
    add(m_rcs, p.rcs_tank_cg_m, jnp.zeros((3, 3)))

    mass = ordered_sum(jnp.stack(parts_m))
    cg = ordered_sum(jnp.stack([mk * rk for mk, rk in zip(parts_m, parts_r)])) / mass
    inertia = jnp.zeros((3, 3))
    for mk, rk, ik in zip(parts_m, parts_r, parts_i):
        inertia = inertia + ik + _point(mk, rk - cg)
    return MassProperties(mass_kg=mass, cg_m=cg, inertia_kgm2=inertia)
