"""Terrain chosen in the scenario (world/terrain.py TR-1…TR-5): the profile from a CSV against
its points, the seeded crater field's reproducibility and statistics, the landing radar over a
built step and ramp against the geometry, and the validation of [world.terrain]."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lemsim  # noqa: F401  (float64)
from lemsim.sensors.landing_radar import ray_terrain_range
from lemsim.sim import scenario
from lemsim.world import terrain as T

R = 1_738_090.0


def _write(tmp_path, rows, header="distance_m,height_m", name="p.csv"):
    path = tmp_path / name
    path.write_text("# test profile\n" + header + "\n" + "\n".join(f"{a},{b}" for a, b in rows) + "\n")
    return path


def _track(lat0, lon0, az):
    """Start unit vector and start heading (numpy, independent of the builder)."""
    u0 = np.array([math.cos(lat0) * math.cos(lon0), math.cos(lat0) * math.sin(lon0), math.sin(lat0)])
    east = np.array([-math.sin(lon0), math.cos(lon0), 0.0])
    north = np.cross(u0, east)
    return u0, math.cos(az) * north + math.sin(az) * east


def _on_track(u0, t0, s, cross=0.0):
    th = np.asarray(s) / R
    p = np.cos(th)[:, None] * u0 + np.sin(th)[:, None] * t0
    n = np.cross(u0, t0)
    c = cross / R
    p = np.cos(c) * p + np.sin(c) * n
    return np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1])), np.arctan2(p[:, 1], p[:, 0])


LAT0, LON0, AZ = math.radians(0.7), math.radians(24.5), math.radians(-80.0)


@pytest.fixture(scope="module")
def profile():
    rng = np.random.default_rng(5)
    d = np.cumsum(rng.uniform(300.0, 700.0, 40))
    d = np.concatenate([[0.0], d])
    h = np.round(rng.uniform(-80.0, 120.0, d.size), 2)
    terr = T.great_circle_profile_terrain(d, h, LAT0, LON0, AZ, half_width_m=2_000.0, spacing_m=20.0,
                                          reference_radius_m=R)
    return d, h, terr


def test_profile_heights_on_the_track_match_the_file(profile, tmp_path):
    d, h, terr = profile
    dr, hr = T.read_profile_csv(_write(tmp_path, zip(d, h)))
    assert np.array_equal(dr, d) and np.array_equal(hr, h)
    u0, t0 = _track(LAT0, LON0, AZ)
    height = jax.jit(jax.vmap(lambda la, lo: T.terrain_height_m(terr, la, lo)))
    # midway between file points the profile is linear: the grid reproduces it closely
    mid = 0.5 * (d[1:] + d[:-1])
    lat, lon = _on_track(u0, t0, mid)
    assert np.max(np.abs(np.asarray(height(lat, lon)) - 0.5 * (h[1:] + h[:-1]))) < 0.02
    # at the file points themselves (kinks) within a slope jump times a grid spacing
    lat, lon = _on_track(u0, t0, d[1:-1])
    slopes = np.diff(h) / np.diff(d)
    bound = np.abs(np.diff(slopes)) * 20.0 + 0.02
    assert np.all(np.abs(np.asarray(height(lat, lon)) - h[1:-1]) <= bound)
    # across the track: full height to the half width, half at 1.5 half widths, 0 beyond twice
    for cross, w in ((1_500.0, 1.0), (-3_000.0, 0.5), (4_300.0, 0.0)):
        lat, lon = _on_track(u0, t0, mid[5:10], cross)
        expected = w * 0.5 * (h[6:11] + h[5:10])
        assert np.max(np.abs(np.asarray(height(lat, lon)) - expected)) < 0.05


def test_profile_file_errors_name_the_field(tmp_path):
    base = scenario.load("descent").model_dump(exclude_none=True)

    def build(path, **extra):
        terr = {"kind": "profile", "profile_csv": str(path), "start_latitude_deg": 0.7,
                "start_longitude_deg": 24.5, "azimuth_deg": -90.0, **extra}
        with pytest.raises(scenario.ScenarioError) as info:
            scenario.build(scenario.parse({**base, "world": {"terrain": terr}}))
        return str(info.value)

    assert "world.terrain.profile_csv" in build(tmp_path / "absent.csv") and "does not exist" in build(tmp_path / "x.csv")
    cases = {
        "header": _write(tmp_path, [(0, 1), (10, 2)], header="d,h", name="a.csv"),
        "not a number": _write(tmp_path, [(0, 1), ("ten", 2)], name="b.csv"),
        "finite": _write(tmp_path, [(0, 1), (10, "nan")], name="c.csv"),
        "increase": _write(tmp_path, [(0, 1), (10, 2), (10, 3)], name="d.csv"),
        "±20,000": _write(tmp_path, [(0, 1), (10, 25_000)], name="e.csv"),
        "at least 2": _write(tmp_path, [(0, 1)], name="f.csv"),
        "expected 2 values": _write(tmp_path, [(0, "1,3"), (10, 2)], name="g.csv"),
    }
    for words, path in cases.items():
        msg = build(path)
        assert "world.terrain.profile_csv" in msg and words in msg, (words, msg)
    # too fine a grid for the area
    msg = build(_write(tmp_path, [(0, 0), (400_000, 0)], name="h.csv"), spacing_m=1.0)
    assert "world.terrain.spacing_m" in msg
    # the scenario model itself: a profile without its track
    with pytest.raises(scenario.ScenarioError) as info:
        scenario.parse({**base, "world": {"terrain": {"kind": "profile", "profile_csv": "x.csv"}}})
    assert "world.terrain.start_latitude_deg" in str(info.value)
    with pytest.raises(scenario.ScenarioError) as info:
        scenario.parse({**base, "world": {"terrain": {"kind": "craters", "density_per_km2": -1.0}}})
    assert "world.terrain.density_per_km2" in str(info.value)


def test_shipped_profile_scenario_builds_with_the_site_on_the_sphere():
    built = scenario.build(scenario.load("descent-profile"))
    terr = built.params.terrain
    assert float(T.terrain_height_m(terr, math.radians(0.6833), math.radians(23.7167))) == pytest.approx(0.0, abs=0.5)
    d, h = T.read_profile_csv(T.example_profile_path())
    assert np.ptp(np.asarray(terr.heights_m)) == pytest.approx(np.ptp(h), rel=0.05)


def test_crater_field_is_reproducible_from_its_seed():
    a, ca = T.crater_field_terrain(11, 0.01, 0.4, half_size_m=2_000.0, spacing_m=20.0)
    b, cb = T.crater_field_terrain(11, 0.01, 0.4, half_size_m=2_000.0, spacing_m=20.0)
    c, cc = T.crater_field_terrain(12, 0.01, 0.4, half_size_m=2_000.0, spacing_m=20.0)
    assert np.array_equal(np.asarray(a.heights_m), np.asarray(b.heights_m)) and np.array_equal(ca, cb)
    assert not np.array_equal(np.asarray(a.heights_m), np.asarray(c.heights_m))
    # the edges are on the sphere, so beyond the grid the terrain is the sphere
    h = np.asarray(a.heights_m)
    assert np.all(h[0] == 0) and np.all(h[-1] == 0) and np.all(h[:, 0] == 0) and np.all(h[:, -1] == 0)


def test_crater_population_statistics():
    half, dens, dmin, dmax, b = 3_000.0, 15.0, 20.0, 800.0, 2.0
    lam = dens * (2 * half / 1000.0) ** 2                        # 540 expected per field
    pops = [T.crater_population(s, half, dens, dmin, dmax, b) for s in range(200)]
    counts = np.array([len(p) for p in pops])
    # Poisson: the mean within 4 standard errors, the variance/mean (dispersion) near 1
    assert abs(counts.mean() - lam) <= 4.0 * math.sqrt(lam / counts.size)
    assert 0.75 <= counts.var(ddof=1) / counts.mean() <= 1.3
    allc = np.concatenate(pops)
    assert np.all(np.abs(allc[:, :2]) <= half)
    assert allc[:, 2].min() >= dmin and allc[:, 2].max() <= dmax
    # the size law: fraction above 2 D_min of the truncated N(>D) ∝ D^-b
    p_big = ((2 * dmin) ** -b - dmax ** -b) / (dmin ** -b - dmax ** -b)
    frac = np.mean(allc[:, 2] > 2 * dmin)
    assert abs(frac - p_big) <= 4.0 * math.sqrt(p_big * (1 - p_big) / len(allc))
    # and the cumulative slope between 40 and 160 m: N(>40)/N(>160) = ((40^-b − Dmax^-b)/(160^-b − Dmax^-b))
    ratio = np.sum(allc[:, 2] > 40.0) / np.sum(allc[:, 2] > 160.0)
    assert ratio == pytest.approx((40.0 ** -b - dmax ** -b) / (160.0 ** -b - dmax ** -b), rel=0.1)


def test_crater_depth_to_diameter_ratio_on_the_grid():
    """An isolated crater of the field, measured through terrain_height_m: rim crest to floor
    over D is the chosen 0.196, the rim above the sphere 0.036 D."""
    lat0, lon0 = 0.0, 0.3
    terr, craters = T.crater_field_terrain(4, lat0, lon0, half_size_m=2_000.0, density_per_km2=2.0,
                                           diameter_min_m=200.0, diameter_max_m=400.0, spacing_m=5.0)
    xy, dia = craters[:, :2], craters[:, 2]
    dist = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.diag(np.full(len(dia), np.inf))
    lonely = np.where(np.all(dist > 1.5 * (dia[:, None] + dia[None]), axis=1))[0]
    assert lonely.size >= 1
    k = lonely[np.argmax(dia[lonely])]
    (x, y), big = xy[k], dia[k]
    height = jax.jit(jax.vmap(lambda la, lo: T.terrain_height_m(terr, la, lo)))

    def at(east, north):
        return np.asarray(height(lat0 + north / R, lon0 + east / (R * math.cos(lat0))))

    ang = np.linspace(0.0, 2 * np.pi, 72, endpoint=False)
    rim = at(x + 0.5 * big * np.cos(ang), y + 0.5 * big * np.sin(ang)).mean()
    floor = at(np.array([x]), np.array([y]))[0]
    # bilinear interpolation across the rim's kink (slope jump Δ ≈ 2·0.196·2 + 3·0.036·2·27/26
    # ≈ 1.01) reads low by at most Δ·spacing/4 ≈ 1.3 m; the floor is smooth
    kink = (4 * 0.196 + 6 * 0.036 * 27 / 26) * 5.0 / 4
    assert abs((rim - floor) - 0.196 * big) <= kink + 0.05
    assert abs(rim - 0.036 * big) <= kink
    edge = at(x + 1.5 * big * np.cos(ang), y + 1.5 * big * np.sin(ang))   # ρ = 3: the ejecta end
    assert np.max(np.abs(edge)) < 0.02


def _ray_in_track_plane(s_vehicle, altitude, angle_from_down):
    """Vehicle over the track at along-track s, altitude above R; beam in the track plane,
    ``angle_from_down`` from the local downward vertical toward +track."""
    u0, t0 = _track(LAT0, LON0, AZ)
    th = s_vehicle / R
    up = math.cos(th) * u0 + math.sin(th) * t0
    fwd = -math.sin(th) * u0 + math.cos(th) * t0
    p = (R + altitude) * up
    d = -math.cos(angle_from_down) * up + math.sin(angle_from_down) * fwd
    return p, d, u0, t0


def _sphere_range(p, d, radius):
    b = p @ d
    return -b - math.sqrt(b * b - (p @ p - radius * radius))


def test_landing_radar_range_over_a_built_step():
    """A 150 m step in the profile at 10 km: beams landing short of it see the sphere R, beams
    landing beyond it the sphere R + 150 m (closed-form ray/sphere intersections)."""
    terr = T.great_circle_profile_terrain([0.0, 10_000.0, 10_001.0, 16_000.0], [0.0, 0.0, 150.0, 150.0],
                                          LAT0, LON0, AZ, half_width_m=3_000.0, spacing_m=20.0,
                                          reference_radius_m=R)
    rng = jax.jit(lambda p, d: ray_terrain_range(terr, p, d)[0])
    for s_v, alt, ang, level in ((6_000.0, 3_000.0, math.radians(40.0), 0.0),
                                 (8_000.0, 3_000.0, math.radians(45.0), 150.0),
                                 (14_000.0, 2_000.0, math.radians(-30.0), 150.0),
                                 (12_000.0, 1_000.0, math.radians(-75.0), 0.0)):
        p, d, _, _ = _ray_in_track_plane(s_v, alt, ang)
        expected = _sphere_range(p, d, R + level)
        assert float(rng(jnp.asarray(p), jnp.asarray(d))) == pytest.approx(expected, abs=0.05), (s_v, ang)


def test_landing_radar_range_over_a_built_ramp():
    """A 5 % ramp along the track: the slant range against a root of |x(s)| = R + 0.05 σ(x(s))
    found by bisection in the test (σ the along-track distance of the point)."""
    slope = 0.05
    terr = T.great_circle_profile_terrain([0.0, 20_000.0], [0.0, slope * 20_000.0], LAT0, LON0, AZ,
                                          half_width_m=3_000.0, spacing_m=20.0, reference_radius_m=R)
    rng = jax.jit(lambda p, d: ray_terrain_range(terr, p, d)[0])
    for s_v, alt, ang in ((5_000.0, 2_000.0, math.radians(30.0)), (15_000.0, 4_000.0, math.radians(-50.0)),
                          (9_000.0, 800.0, math.radians(60.0))):
        p, d, u0, t0 = _ray_in_track_plane(s_v, alt, ang)

        def f(s):
            x = p + s * d
            sigma = R * math.atan2(x @ t0, x @ u0)
            return np.linalg.norm(x) - (R + slope * sigma)

        lo, hi = 0.0, 3.0 * alt / math.cos(ang)
        assert f(lo) > 0 > f(hi)
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if f(mid) > 0 else (lo, mid)
        assert float(rng(jnp.asarray(p), jnp.asarray(d))) == pytest.approx(0.5 * (lo + hi), abs=0.05)
