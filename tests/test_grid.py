"""Strain stage: per-particle finite strain, exact disc-cell gridding, masking, entry point.

Tolerances: affine motions are recovered to 1e-12 (absolute, dimensionless strain; the
computation is exact up to rounding of O(1e-15) for coordinates of O(100 m)); disc-cell
overlap areas are exact to 1e-12 relative; the gridded solid fraction integrates to the
total disc area to 1e-12 relative.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from pipeline import grid as gm
from pipeline import strain as sk
from pipeline.io import VarSpec, read_dataset, write_dataset

TOL = 1e-12


@pytest.fixture(scope="module")
def packing():
    """A jittered hexagonal packing of 1-2 m discs in 120 x 40 m (about 1.3k discs)."""
    return sk.hexagonal_packing(120.0, 40.0, 2.0, 0.8, 1.0, seed=3)


@pytest.fixture(scope="module")
def small_scene(scene):
    """The default scene with a grid window around the synthetic packing (h = 2 m)."""
    return scene.replace(
        **{
            "domain.width": 120.0,
            "domain.height": 40.0,
            "grid.window": {"x_min": -20.0, "x_max": 160.0, "z_min": -20.0, "z_max": 60.0},
            "fault.x0": 60.0,
            "acquisition.shots": {"first": 20.0, "last": 100.0, "count": 2},
            "acquisition.receivers": {"first": 10.0, "last": 110.0, "spacing": 4.0, "depth": 2.0},
        }
    )


def affine(x, z, f, c=(0.0, 0.0)):
    return f[0, 0] * x + f[0, 1] * z + c[0], f[1, 0] * x + f[1, 1] * z + c[1]


def dem_for(x, z, r, moves, material=None):
    xs, zs = [x], [z]
    for xn, zn in moves:
        xs.append(xn)
        zs.append(zn)
    mat = np.zeros(x.size, dtype=np.int32) if material is None else material
    return gm.dem_dataset(np.arange(len(xs), dtype=float), np.array(xs), np.array(zs), r, mat)


def green_shear(f):
    e = (f.T @ f - np.eye(2)) / 2
    return np.sqrt(((e[0, 0] - e[1, 1]) / 2) ** 2 + e[0, 1] ** 2)


# ------------------------------------------------------------------ overlap kernel


def test_corner_area_matches_quadrature():
    # quadrature in theta (x = sin theta) removes the square-root end singularities
    rng = np.random.default_rng(0)
    for a, b in rng.uniform(-1.2, 1.2, (25, 2)):

        def column(th, b=b):
            s = np.cos(th)
            return max(min(b, s) + s, 0.0) * np.cos(th)

        lo, hi = -np.pi / 2, np.arcsin(min(max(a, -1.0), 1.0))
        c = np.arcsin(np.sqrt(max(1 - b * b, 0.0)))
        kinks = [p for p in (-c, c) if lo < p < hi]
        num = integrate.quad(column, lo, hi, points=kinks or None, epsabs=1e-15, limit=200)[0] if hi > lo else 0.0
        assert sk.unit_disc_corner_area(a, b) == pytest.approx(num, abs=1e-13)
    assert sk.unit_disc_corner_area(1.0, 1.0) == pytest.approx(np.pi, rel=1e-15)
    assert sk.unit_disc_corner_area(0.0, 0.0) == pytest.approx(np.pi / 4, rel=1e-15)


def test_disc_cell_weights_exact_cases():
    # a disc centred on a grid node with cells larger than the disc: a quarter in each of 4
    cell, area = sk.disc_cell_weights(np.array([4.0]), np.array([6.0]), np.array([0.7]), 0.0, 0.0, 2.0, 10, 10)
    got = area[0][cell[0] >= 0]
    assert got.size == 4
    np.testing.assert_allclose(got, np.pi * 0.49 / 4, rtol=1e-14)
    assert sorted(cell[0][cell[0] >= 0]) == [2 * 10 + 1, 2 * 10 + 2, 3 * 10 + 1, 3 * 10 + 2]
    # a disc centred on the grid's left edge keeps exactly the half inside the grid
    cell, area = sk.disc_cell_weights(np.array([0.0]), np.array([5.0]), np.array([1.3]), 0.0, 0.0, 1.0, 10, 10)
    assert area.sum() == pytest.approx(np.pi * 1.3**2 / 2, rel=1e-14)
    assert (cell[area > 0] % 10 <= 1).all()
    # polydisperse discs on a fine grid: rows sum to pi R^2 to 1e-12
    rng = np.random.default_rng(1)
    n = 500
    xc, zc, r = rng.uniform(3, 27, n), rng.uniform(3, 17, n), rng.uniform(0.3, 1.5, n)
    for h in (0.37, 1.0, 3.0):
        cell, area = sk.disc_cell_weights(xc, zc, r, 0.0, 0.0, h, int(30 / h) + 1, int(20 / h) + 1)
        np.testing.assert_allclose(area.sum(axis=1), np.pi * r**2, rtol=1e-12)


def test_disc_cell_weight_single_cell_quadrature():
    # one off-centre disc: each cell's area against quadrature of the disc's chord length
    # inside the cell's z range, in theta (x = xc + r sin theta) to remove the end singularity
    xc, zc, r, h = 1.37, 2.21, 1.1, 0.8
    cell, area = sk.disc_cell_weights(np.array([xc]), np.array([zc]), np.array([r]), 0.0, 0.0, h, 8, 8)
    assert (cell[0] >= 0).sum() == 13  # 4 x 4 cells touched less 3 corners the disc misses
    assert area.sum() == pytest.approx(np.pi * r * r, rel=1e-14)
    for c, a in zip(cell[0], area[0], strict=True):
        if c < 0:
            continue
        iz, ix = divmod(int(c), 8)

        def chord(th, iz=iz):
            s = r * np.cos(th)
            lo, hi = max(zc - s, iz * h), min(zc + s, (iz + 1) * h)
            return max(hi - lo, 0.0) * r * np.cos(th)

        def theta(x):
            return np.arcsin(np.clip((x - xc) / r, -1.0, 1.0))

        t0, t1 = theta(ix * h), theta((ix + 1) * h)
        kinks = [
            theta(xc + sgn * np.sqrt(r * r - (zl - zc) ** 2))
            for zl in (iz * h, (iz + 1) * h)
            if abs(zl - zc) < r
            for sgn in (-1, 1)
        ]
        kinks = [p for p in kinks if t0 < p < t1]
        num = integrate.quad(chord, t0, t1, points=kinks or None, epsabs=1e-15, limit=200)[0]
        assert a == pytest.approx(num, abs=1e-13)


# ------------------------------------------------------------ per-particle strain


AFFINE = {
    "stretch": np.array([[1.2, 0.0], [0.0, 1.0]]),
    "compaction": np.array([[1.0, 0.0], [0.0, 0.85]]),
    "simple_shear": np.array([[1.0, 0.4], [0.0, 1.0]]),
    "general": np.array([[1.1, 0.3], [-0.05, 0.9]]),
}


@pytest.mark.parametrize("name", sorted(AFFINE))
def test_affine_recovered_per_particle(packing, name):
    x, z, r = packing
    f0 = AFFINE[name]
    nb = sk.reference_neighbourhood(x, z, r)
    ok = nb.flag == sk.FLAG_OK
    assert ok.mean() > 0.95
    xn, zn = affine(x, z, f0, (7.5, -3.25))
    f = sk.deformation_gradient(nb, x, z, xn, zn)
    assert np.abs(f[ok] - f0).max() < TOL
    eps, gam, flag = sk.particle_strain(nb, x, z, xn, zn)
    assert np.abs(eps[ok] - (np.linalg.det(f0) - 1)).max() < TOL
    assert np.abs(gam[ok] - green_shear(f0)).max() < TOL
    assert np.isnan(eps[~ok]).all() and np.isnan(gam[~ok]).all()


@pytest.mark.parametrize("name", sorted(AFFINE))
def test_affine_recovered_on_grid(packing, small_scene, name):
    x, z, r = packing
    f0 = AFFINE[name]
    ds = gm.compute_strain(dem_for(x, z, r, [affine(x, z, f0, (2.0, 1.0))]), small_scene)
    last = ds.isel(throw=-1)
    rock = last["rock_mask"].values == 1
    assert rock.sum() > 500
    assert np.abs(last["volumetric_strain"].values[rock] - (np.linalg.det(f0) - 1)).max() < TOL
    assert np.abs(last["max_shear_strain"].values[rock] - green_shear(f0)).max() < TOL
    # the reference throw is undeformed
    first = ds.isel(throw=0)
    assert np.nanmax(np.abs(first["volumetric_strain"].values)) < TOL


def test_smooth_field_converges_second_order(packing):
    # x = X + a sin(kX) + c sin(kZ), z = Z + b sin(kZ): the fitted F differs from the local
    # analytic F by the neglected Taylor term, |error| <= (a + b + c) k^2 D (D = 2 m, the
    # neighbourhood size), so halving k quarters the error (ratio > 3 asserted).
    x, z, r = packing
    nb = sk.reference_neighbourhood(x, z, r)
    ok = nb.flag == sk.FLAG_OK
    a, b, c = 0.3, 0.2, 0.1
    errors = []
    for wavelength in (30.0, 60.0, 120.0):
        k = 2 * np.pi / wavelength
        xn = x + a * np.sin(k * x) + c * np.sin(k * z)
        zn = z + b * np.sin(k * z)
        exact = (1 + a * k * np.cos(k * x)) * (1 + b * k * np.cos(k * z)) - 1
        eps = sk.particle_strain(nb, x, z, xn, zn)[0]
        err = np.abs(eps - exact)[ok].max()
        assert err < (a + b + c) * k * k * 2.0
        errors.append(err)
    assert errors[0] / errors[1] > 3.0 and errors[1] / errors[2] > 3.0


def test_rigid_rotation_gives_no_strain(packing, small_scene):
    x, z, r = packing
    th = np.radians(30.0)
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    nb = sk.reference_neighbourhood(x, z, r)
    xn, zn = affine(x, z, rot, (40.0, -10.0))
    eps, gam, flag = sk.particle_strain(nb, x, z, xn, zn)
    ok = flag == sk.FLAG_OK
    assert np.abs(eps[ok]).max() < TOL
    assert np.abs(gam[ok]).max() < TOL
    ds = gm.compute_strain(dem_for(x, z, r, [(xn, zn)]), small_scene)
    last = ds.isel(throw=-1)
    rock = last["rock_mask"].values == 1
    assert np.abs(last["volumetric_strain"].values[rock]).max() < TOL
    assert np.abs(last["max_shear_strain"].values[rock]).max() < TOL


def test_degenerate_neighbourhoods_flagged():
    # a chain of touching discs (collinear neighbours), a lone disc, and a good cluster
    chain_x = np.arange(10) * 2.0
    chain_z = np.zeros(10)
    lone_x, lone_z = np.array([100.0]), np.array([100.0])
    gx, gz, gr = sk.hexagonal_packing(20.0, 20.0, 2.0, 0.9, 1.0, seed=0, jitter=False)
    gx, gz = gx + 200.0, gz + 200.0
    x = np.concatenate([chain_x, lone_x, gx])
    z = np.concatenate([chain_z, lone_z, gz])
    r = np.concatenate([np.full(11, 1.0), gr])
    nb = sk.reference_neighbourhood(x, z, r, factor=2.5)
    assert (nb.flag[1:9] == sk.FLAG_COLLINEAR).all()  # 3-4 neighbours, all on one line
    assert nb.flag[10] == sk.FLAG_TOO_FEW
    assert (nb.flag[11:] == sk.FLAG_OK).sum() > 0.5 * gx.size
    xn, zn = 1.1 * x, 0.95 * z
    eps, gam, flag = sk.particle_strain(nb, x, z, xn, zn)
    bad = flag != sk.FLAG_OK
    assert np.isnan(eps[bad]).all() and np.isnan(gam[bad]).all()
    assert np.isfinite(eps[~bad]).all()
    # a mirror image inverts every neighbourhood: det F = -1 -> flagged, NaN
    eps, gam, flag = sk.particle_strain(nb, x, z, -x, z)
    assert (flag[nb.flag == sk.FLAG_OK] == sk.FLAG_INVERTED).all()
    assert np.isnan(eps).all()


def test_too_few_neighbours_threshold():
    x = np.array([0.0, 2.0, 1.0, 10.0])
    z = np.array([0.0, 0.0, 1.7, 10.0])
    r = np.ones(4)
    nb = sk.reference_neighbourhood(x, z, r, min_neighbours=3)
    assert (nb.count[:3] == 2).all()
    assert (nb.flag == sk.FLAG_TOO_FEW).all()
    nb = sk.reference_neighbourhood(x, z, r, min_neighbours=2)
    assert (nb.flag[:3] == sk.FLAG_OK).all()


# ---------------------------------------------------------------------- gridding


def test_solid_fraction_integrates_to_particle_area(packing, small_scene):
    x, z, r = packing
    xn, zn = affine(x, z, AFFINE["general"], (1.0, 2.0))
    ds = gm.compute_strain(dem_for(x, z, r, [(xn, zn)]), small_scene)
    h = small_scene.grid.spacing
    total = np.pi * np.sum(r**2)
    for t in range(ds.sizes["throw"]):
        area = float(ds["solid_fraction"].isel(throw=t).sum()) * h * h
        assert area == pytest.approx(total, rel=1e-12)
    assert ds["solid_fraction"].max() <= 1.0 + 1e-12  # no overlaps in this packing


def test_tilted_slab_free_surface_mask(scene):
    # discs of a packing below the plane z = 20 + 0.25 x; the window extends past the slab
    x, z, r = sk.hexagonal_packing(80.0, 60.0, 2.0, 0.8, 1.0, seed=5)
    slope, z0 = 0.25, 20.0
    keep = z + r <= z0 + slope * x
    x, z, r = x[keep], z[keep], r[keep]
    sc = scene.replace(
        **{
            "domain.width": 80.0,
            "domain.height": 60.0,
            "grid.window": {"x_min": -10.0, "x_max": 100.0, "z_min": -4.0, "z_max": 60.0},
            "acquisition.shots": {"first": 20.0, "last": 60.0, "count": 2},
            "acquisition.receivers": {"first": 10.0, "last": 70.0, "spacing": 4.0, "depth": 2.0},
            "fault.x0": 40.0,
        }
    )
    ds = gm.compute_strain(dem_for(x, z, r, [(x, z)]), sc).isel(throw=-1)
    h = sc.grid.spacing
    xc, zc = ds["x"].values, ds["z"].values
    plane = z0 + slope * xc
    mask = ds["rock_mask"].values
    inside = (xc > 2.0) & (xc < 78.0)
    # free surface: between the plane minus one lattice row + diameter, and the plane
    fs = ds["free_surface"].values
    assert np.all(fs[inside] <= plane[inside] + slope * h / 2 + 1e-9)
    assert np.all(fs[inside] >= plane[inside] - 2.0 * 2.0 - slope * h / 2)
    assert np.isnan(fs[(xc < -1.0) | (xc > 81.0)]).all()
    zz = zc[:, None]
    margin = 2.0 * 2.0 + slope * h
    below = (zz < plane[None, :] - margin) & (zz > 1.5) & inside[None, :]
    above = zz > plane[None, :] + slope * h
    assert (mask[below] == 1).all()
    assert (mask[above] == 0).all()
    assert (mask[zz[:, 0] < 0.0, :] == 0).all()  # below the base of the slab
    assert (mask[:, (xc < -1.0) | (xc > 81.0)] == 0).all()  # beside the slab
    assert np.isnan(ds["volumetric_strain"].values[mask == 0]).all()
    assert (ds["material"].values[mask == 0] == -1).all()
    assert (ds["marker_layer"].values[mask == 0] == -1).all()
    assert np.isfinite(ds["volumetric_strain"].values[mask == 1]).all()


def test_material_and_marker_layers(packing, small_scene):
    x, z, r = packing
    mat = (z > 20.0).astype(np.int32)
    sc = small_scene.replace(
        **{
            "materials.soft": dict(small_scene.raw["materials"]["rock"]),
            "layers": [{"material": "rock", "top": 20.0}, {"material": "soft", "top": 40.0}],
        }
    )
    ds = gm.compute_strain(dem_for(x, z, r, [(x, z)], material=mat), sc, gm.StrainOptions(marker_bands=4)).isel(throw=0)
    zc = ds["z"].values
    rock = ds["rock_mask"].values == 1
    m = ds["material"].values
    mk = ds["marker_layer"].values
    lower = rock & (zc[:, None] < 18.0)
    upper = rock & (zc[:, None] > 22.0)
    assert (m[lower] == 0).all() and (m[upper] == 1).all()
    # bands of 10 m in initial height
    assert (mk[rock & (zc[:, None] < 8.0)] == 0).all()
    assert (mk[rock & (zc[:, None] > 12.0) & (zc[:, None] < 18.0)] == 1).all()
    assert set(np.unique(mk[rock])) == {0, 1, 2, 3}
    assert ds.attrs["material_names"] == "rock soft"


def test_grid_spec_cells(small_scene):
    g = gm.GridSpec.from_scene(small_scene)
    assert (g.nx, g.nz) == (90, 40)
    np.testing.assert_allclose(g.x[[0, -1]], [-19.0, 159.0], rtol=1e-15)
    g = gm.GridSpec.from_scene(small_scene.replace(**{"grid.spacing": 3.0}))  # 180/3, 80/3 = 26.7
    assert (g.nx, g.nz) == (60, 27)
    assert g.z_min + g.nz * g.spacing >= 60.0


def test_marker_band_indices():
    idx = gm.marker_band(np.array([-1.0, 0.0, 9.99, 10.0, 99.9, 100.0, 150.0]), 100.0, 10)
    np.testing.assert_array_equal(idx, [0, 0, 0, 1, 9, 9, 9])


def test_invariance_to_particle_ordering(packing, small_scene):
    x, z, r = packing
    xn, zn = sk.fault_displacement(x, z, 60.0, 60.0, 3.0)
    xn = xn + 0.02 * np.sin(z)  # a non-affine wobble
    ds1 = gm.compute_strain(dem_for(x, z, r, [(xn, zn)]), small_scene)
    perm = np.random.default_rng(7).permutation(x.size)
    ds2 = gm.compute_strain(dem_for(x[perm], z[perm], r[perm], [(xn[perm], zn[perm])]), small_scene)
    for var in ("volumetric_strain", "max_shear_strain", "solid_fraction"):
        np.testing.assert_allclose(ds1[var].values, ds2[var].values, rtol=0, atol=1e-12)
    for var in ("material", "marker_layer", "rock_mask", "flagged_particles"):
        np.testing.assert_array_equal(ds1[var].values, ds2[var].values)
    nb1 = sk.reference_neighbourhood(x, z, r)
    nb2 = sk.reference_neighbourhood(x[perm], z[perm], r[perm])
    e1 = sk.particle_strain(nb1, x, z, xn, zn)[0]
    e2 = sk.particle_strain(nb2, x[perm], z[perm], xn[perm], zn[perm])[0]
    np.testing.assert_allclose(e1[perm], e2, rtol=0, atol=1e-12)


def test_faulted_set_concentrates_strain_on_fault(small_scene):
    x, z, r = sk.hexagonal_packing(120.0, 40.0, 2.0, 0.8, 1.0, seed=11)
    f = small_scene.fault
    moves = [sk.fault_displacement(x, z, f.x0, f.dip, t) for t in (2.0, 4.0)]
    ds = gm.compute_strain(dem_for(x, z, r, moves), small_scene)
    stat = gm.fault_band_statistic(ds, small_scene)
    assert stat["band_cells"] > 50 and stat["away_cells"] > 300
    assert stat["away_abs_volumetric"] < TOL and stat["away_shear"] < TOL  # rigid blocks
    assert stat["band_abs_volumetric"] > 1e-3 and stat["band_shear"] > 1e-2
    assert stat["ratio_shear"] > 1e6


# ------------------------------------------------------------------- entry point


def write_dem(path, scene, x, z, r, moves):
    ds = dem_for(x, z, r, moves)
    ds = ds.assign_coords(throw=("throw", np.array([0.0, 4.0]), ds["throw"].attrs))
    write_dataset(ds, path, stage="fault", scene=scene, realization=0)
    return path


def test_entry_point_writes_contract(tmp_path, small_scene, packing):
    import yaml

    x, z, r = packing
    scene_file = tmp_path / "scene.yaml"
    scene_file.write_text(yaml.safe_dump(small_scene.raw))
    dem = write_dem(tmp_path / "dem.nc", small_scene, x, z, r, [sk.fault_displacement(x, z, 60.0, 60.0, 4.0)])
    out = tmp_path / "strain.nc"
    rc = gm.main(
        ["--scene", str(scene_file), "--input", str(dem), "--out", str(out), "--plot", str(tmp_path / "plots")]
    )
    assert rc == 0
    ds = read_dataset(
        out,
        {
            "volumetric_strain": VarSpec("1", ("throw", "z", "x"), allow_nan=True),
            "max_shear_strain": VarSpec("1", ("throw", "z", "x"), allow_nan=True),
            "solid_fraction": VarSpec("1", ("throw", "z", "x")),
            "material": VarSpec("1", ("throw", "z", "x")),
            "marker_layer": VarSpec("1", ("throw", "z", "x")),
            "rock_mask": VarSpec("1", ("throw", "z", "x")),
            "free_surface": VarSpec("m", ("throw", "x"), allow_nan=True),
            "throw": VarSpec("m", ("throw",)),
            "x": VarSpec("m", ("x",)),
            "z": VarSpec("m", ("z",)),
        },
    )
    for name, var in list(ds.data_vars.items()) + list(ds.coords.items()):
        assert "units" in var.attrs and "long_name" in var.attrs, name
    assert ds.attrs["stage"] == "grid" and ds.attrs["realization"] == 0
    assert ds["z"].attrs["positive"] == "up"
    assert ds.sizes == {"throw": 2, "z": 40, "x": 90}
    assert ds["rock_mask"].dtype == np.int8 and ds["material"].dtype == np.int32
    assert (tmp_path / "plots" / "volumetric_strain.png").stat().st_size > 10_000
    assert (tmp_path / "plots" / "max_shear_strain.png").is_file()


def test_entry_point_refuses_bad_input(tmp_path, small_scene, packing, capsys):
    import yaml

    x, z, r = packing
    scene_file = tmp_path / "scene.yaml"
    scene_file.write_text(yaml.safe_dump(small_scene.raw))
    ds = dem_for(x, z, r, [(x, z)]).drop_vars("radius")
    write_dataset(ds, tmp_path / "dem.nc", stage="fault")
    out = tmp_path / "strain.nc"
    rc = gm.main(["--scene", str(scene_file), "--input", str(tmp_path / "dem.nc"), "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "radius" in err and "dem.nc" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    # a reference throw that is not 0 is refused too
    ds = dem_for(x, z, r, [(x, z)]).assign_coords(throw=("throw", [1.0, 2.0], {"units": "m", "long_name": "t"}))
    write_dataset(ds, tmp_path / "dem2.nc", stage="fault")
    rc = gm.main(["--scene", str(scene_file), "--input", str(tmp_path / "dem2.nc"), "--out", str(out)])
    assert rc == 2 and "throw" in capsys.readouterr().err
    assert not out.exists()


def test_band_statistic_from_dem_file(tmp_path, small_scene):
    x, z, r = sk.hexagonal_packing(120.0, 40.0, 2.0, 0.8, 1.0, seed=2)
    dem = write_dem(tmp_path / "dem.nc", small_scene, x, z, r, [sk.fault_displacement(x, z, 60.0, 60.0, 4.0)])
    stat = gm.fault_band_statistic_from_dem(dem, small_scene)
    assert stat["throw"] == 4.0
    assert stat["ratio_volumetric"] > 1e6 and stat["ratio_shear"] > 1e6


@pytest.mark.slow
def test_paper_size_benchmark_under_a_minute():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "benchmarks" / "grid_speed.py"
    spec = importlib.util.spec_from_file_location("grid_speed", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    benchmark = module.benchmark
    res = benchmark(n_target=290_000, n_throws=8)
    assert res["n_particles"] > 280_000
    assert res["wall_s"] < 60.0


def test_plot_helpers(tmp_path, packing, small_scene):
    import matplotlib.pyplot as plt

    from pipeline import plotting

    x, z, r = packing
    ds = gm.compute_strain(dem_for(x, z, r, [sk.fault_displacement(x, z, 60.0, 60.0, 4.0)]), small_scene)
    assert plotting.symmetric_limit(np.array([np.nan, -2.0, 1.0]), 1.0) == 2.0
    assert plotting.symmetric_limit(np.array([np.nan])) == 1e-6
    png = plotting.strain_panels(ds, tmp_path / "a" / "shear.png", field="max_shear_strain", throws=[1.0])
    assert png.stat().st_size > 5_000
    png = plotting.field_map(ds, "solid_fraction", tmp_path / "sf.png", throw=0.0)
    assert png.stat().st_size > 5_000
    fig, ax = plt.subplots()
    assert plotting.field_map(ds, "volumetric_strain", "unused.png", ax=ax) is fig
    plt.close(fig)
    assert not (tmp_path / "unused.png").exists()
