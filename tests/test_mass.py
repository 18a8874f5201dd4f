"""The mass model (vehicle/mass.py) against a part-by-part composition about the CG in numpy."""

import numpy as np
import pytest

import lemsim  # noqa: F401  (float64)
import jax
import jax.numpy as jnp

from lemsim.pytree import replace
from lemsim.vehicle.mass import MassParams, mass_properties


def _parts_about_cg(p: MassParams, dps, aps, rcs, staged):
    """Every part a point mass at its centroid with its own inertia, summed about the CG."""
    a = lambda x: np.asarray(x, dtype=float)  # noqa: E731
    keep = 1.0 - staged
    parts = [(keep * float(p.descent_dry_kg), a(p.descent_dry_cg_m),
              keep * float(p.descent_dry_kg) * np.diag(a(p.descent_dry_gyration_m) ** 2)),
             (float(p.ascent_dry_kg), a(p.ascent_dry_cg_m),
              float(p.ascent_dry_kg) * np.diag(a(p.ascent_dry_gyration_m) ** 2))]
    m_tank = keep * max(dps, 0.0) / 4.0
    for y, z in a(p.dps_tank_yz_m):
        parts.append((m_tank, np.array([float(p.dps_tank_x_m), y, z]),
                      0.4 * m_tank * float(p.dps_tank_radius_m) ** 2 * np.eye(3)))
    parts.append((max(aps, 0.0), a(p.aps_tank_cg_m), 0.4 * max(aps, 0.0) * float(p.aps_tank_radius_m) ** 2 * np.eye(3)))
    parts.append((max(rcs, 0.0), a(p.rcs_tank_cg_m), np.zeros((3, 3))))
    mass = sum(m for m, _, _ in parts)
    cg = sum(m * r for m, r, _ in parts) / mass
    inertia = sum(own + m * (np.dot(r - cg, r - cg) * np.eye(3) - np.outer(r - cg, r - cg)) for m, r, own in parts)
    return mass, cg, inertia


@pytest.mark.parametrize("staged", [0.0, 1.0])
def test_mass_cg_and_inertia_equal_the_parts_summed_about_the_cg(staged):
    p = MassParams.default()
    # a dispersed parameter set too, so no term can hide behind a symmetric default
    q = replace(p, descent_dry_cg_m=jnp.array([2.1, 0.04, -0.03]),
                dps_tank_yz_m=p.dps_tank_yz_m + jnp.array([[0.02, 0.0], [0.0, -0.03], [0.01, 0.01], [0.0, 0.0]]),
                rcs_tank_cg_m=jnp.array([4.6, 0.1, -0.05]))
    f = jax.jit(mass_properties)
    rng = np.random.default_rng(7)
    for params in (p, q):
        for dps, aps, rcs in [(8248.0, 2376.0, 287.0), (0.0, 0.0, 0.0), (-3.0, 1200.0, 50.0),
                              *rng.uniform([0, 0, 0], [8300, 2400, 290], size=(5, 3))]:
            mp = f(params, jnp.float64(dps), jnp.float64(aps), jnp.float64(rcs), jnp.float64(staged))
            mass, cg, inertia = _parts_about_cg(params, dps, aps, rcs, staged)
            assert float(mp.mass_kg) == pytest.approx(mass, rel=1e-14)
            np.testing.assert_allclose(np.asarray(mp.cg_m), cg, rtol=0, atol=1e-12)
            np.testing.assert_allclose(np.asarray(mp.inertia_kgm2), inertia, rtol=1e-11, atol=1e-8)
            # a physical inertia: symmetric, positive definite, every principal moment below the
            # sum of the other two
            ev = np.linalg.eigvalsh(np.asarray(mp.inertia_kgm2))
            assert ev.min() > 0 and all(ev[i] < ev.sum() - ev[i] for i in range(3))
