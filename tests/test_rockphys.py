"""Rock-physics stage: the paper's quadratic Vp law, Vs, density, clamping, fill, entry point.

Tolerances: closed-form values are checked to 1e-12 relative (float64 evaluation of a
quadratic); one-sided slopes at e = 0 by finite differences with step 1e-4, whose truncation
error is 0.25 * 1e-4 * Vp0, so to 3e-5 * Vp0.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
import yaml

from pipeline import rockphys as rp
from pipeline.io import read_dataset, write_dataset

VP0 = 3000.0
REL = 1e-12


# ---------------------------------------------------------------- pure functions


def test_vp_values_at_minus_one_zero_one():
    vp = rp.vp_paper_quadratic(np.array([-1.0, 0.0, 1.0]), VP0)
    np.testing.assert_allclose(vp, [1.25 * VP0, VP0, 0.75 * VP0], rtol=REL)


def test_vp_matches_both_branches():
    e = np.linspace(-1.0, 1.0, 2001)
    vp = rp.vp_paper_quadratic(e, VP0)
    expected = np.where(e < 0, VP0 * (-0.25 * e**2 - 0.5 * e + 1), VP0 * (0.25 * e**2 - 0.5 * e + 1))
    np.testing.assert_allclose(vp, expected, rtol=REL)
    assert np.all(np.diff(vp) <= 0.0)  # compaction raises Vp, dilation lowers it


def test_vp_continuous_with_equal_slopes_at_zero():
    h = 1e-4
    left = (rp.vp_paper_quadratic(0.0, VP0) - rp.vp_paper_quadratic(-h, VP0)) / h
    right = (rp.vp_paper_quadratic(h, VP0) - rp.vp_paper_quadratic(0.0, VP0)) / h
    assert left == pytest.approx(-0.5 * VP0, abs=3e-5 * VP0)
    assert right == pytest.approx(-0.5 * VP0, abs=3e-5 * VP0)
    # continuity: the jump across 0 vanishes with the step (both branches equal Vp0 at 0)
    tiny = 1e-12
    jump = rp.vp_paper_quadratic(tiny, VP0) - rp.vp_paper_quadratic(-tiny, VP0)
    assert abs(jump) <= 1.01 * VP0 * tiny + 1e-12 * VP0


def test_vp_refuses_unclamped_strain():
    with pytest.raises(ValueError, match="clamp"):
        rp.vp_paper_quadratic(np.array([0.0, 1.5]), VP0)


def test_vs_over_vp():
    vp = rp.vp_paper_quadratic(np.linspace(-1, 1, 11), VP0)
    np.testing.assert_allclose(rp.vs_from_vp(vp) / vp, 1 / np.sqrt(3.0), rtol=REL)


def test_clamp_counts_both_sides():
    e = np.array([-3.0, -1.0, -0.2, 0.0, 1.0, 1.0000001, np.nan])
    c, low, high = rp.clamp_strain(e)
    np.testing.assert_array_equal(c[:6], [-1.0, -1.0, -0.2, 0.0, 1.0, 1.0])
    assert np.isnan(c[6])
    np.testing.assert_array_equal(low, [True, False, False, False, False, False, False])
    np.testing.assert_array_equal(high, [False, False, False, False, False, True, False])


def test_density_mass_conservation_and_guard():
    rho0 = 2300.0
    e = np.array([-0.2, 0.0, 0.25, 1.0])
    rho, capped = rp.density_mass_conservation(e, rho0)
    np.testing.assert_allclose(rho, rho0 / (1 + e), rtol=REL)
    np.testing.assert_allclose(rho * (1 + e), rho0, rtol=REL)  # mass per cell kept
    assert not capped.any()
    # e = -1 (volume zero): 1 + e is capped at MIN_VOLUME_RATIO, never inf or a division by 0
    rho, capped = rp.density_mass_conservation(np.array([-1.0, -0.7, -0.5]), rho0)
    np.testing.assert_allclose(rho, rho0 / rp.MIN_VOLUME_RATIO, rtol=REL)
    np.testing.assert_array_equal(capped, [True, True, False])
    assert np.isfinite(rho).all()


def test_density_gardner():
    rho = rp.density_gardner(np.array([3000.0, 1500.0]), 0.31, 0.25)
    np.testing.assert_allclose(rho, 1000 * 0.31 * np.array([3000.0, 1500.0]) ** 0.25, rtol=REL)
    assert rho[0] == pytest.approx(2294.257, abs=1e-3)  # 0.31 * 3000**0.25 g/cc


# ------------------------------------------------------- gridded fields, masking


@pytest.fixture()
def two_material_scene(scene):
    rock = dict(scene.raw["materials"]["rock"])
    soft = {**rock, "vp0": 2000.0, "rho0": 2000.0}
    return scene.replace(
        **{
            "materials": {"rock": rock, "soft": soft},
            "layers": [{"material": "rock", "top": 30.0}, {"material": "soft", "top": 60.0}],
        }
    )


def synthetic_strain(nt=2, nz=6, nx=5):
    """Strain fields with masked rows on top, values outside [-1, 1] and two materials."""
    rng = np.random.default_rng(0)
    eps = rng.uniform(-0.3, 0.3, (nt, nz, nx))
    mask = np.ones((nt, nz, nx), dtype=np.int8)
    mask[:, -2:, :] = 0  # above the free surface
    mask[1, -3, :2] = 0
    eps[mask == 0] = np.nan
    eps[0, 0, 0] = -1.7
    eps[0, 0, 1] = 2.5
    eps[1, 1, 1] = 1.2
    eps[1, 2, 2] = -0.8  # inside [-1, 1] but 1 + e < 0.5: density capped
    mat = np.zeros((nt, nz, nx), dtype=np.int32)
    mat[:, 2:, :] = 1
    mat[mask == 0] = -1
    return eps, mat, mask


def strain_dataset(eps, mat, mask, names="rock soft"):
    nt, nz, nx = eps.shape
    dims = ("throw", "z", "x")
    return xr.Dataset(
        {
            "volumetric_strain": (dims, eps, {"units": "1", "long_name": "volumetric strain"}),
            "max_shear_strain": (dims, np.abs(eps), {"units": "1", "long_name": "max shear strain"}),
            "solid_fraction": (dims, np.full(eps.shape, 0.85), {"units": "1", "long_name": "solid fraction"}),
            "material": (dims, mat, {"units": "1", "long_name": "material"}),
            "marker_layer": (dims, np.where(mask == 1, 0, -1).astype(np.int32), {"units": "1", "long_name": "marker"}),
            "rock_mask": (dims, mask, {"units": "1", "long_name": "rock mask"}),
            "free_surface": (("throw", "x"), np.full((nt, nx), 10.0), {"units": "m", "long_name": "fs"}),
        },
        coords={
            "throw": ("throw", np.arange(nt) * 3.0, {"units": "m", "long_name": "throw"}),
            "z": ("z", np.arange(nz) * 2.0 + 1.0, {"units": "m", "long_name": "height", "positive": "up"}),
            "x": ("x", np.arange(nx) * 2.0 + 1.0, {"units": "m", "long_name": "x"}),
        },
        attrs={"material_names": names},
    )


def test_model_fields_per_material_with_counts(two_material_scene):
    eps, mat, mask = synthetic_strain()
    ds = rp.compute_model(strain_dataset(eps, mat, mask), two_material_scene)
    rock = mask == 1
    vp0 = np.where(mat == 1, 2000.0, 3000.0)
    rho0 = np.where(mat == 1, 2000.0, 2300.0)
    e = np.clip(eps, -1, 1)
    expect_vp = np.where(e < 0, vp0 * (-0.25 * e**2 - 0.5 * e + 1), vp0 * (0.25 * e**2 - 0.5 * e + 1))
    np.testing.assert_allclose(ds["vp"].values[rock], expect_vp[rock], rtol=REL)
    np.testing.assert_allclose(ds["vs"].values[rock], expect_vp[rock] / np.sqrt(3), rtol=REL)
    expect_rho = rho0 / np.maximum(1 + e, rp.MIN_VOLUME_RATIO)
    np.testing.assert_allclose(ds["rho"].values[rock], expect_rho[rock], rtol=REL)
    # clamped cells take the end values of the law
    assert ds["vp"].values[0, 0, 0] == pytest.approx(1.25 * 3000.0, rel=REL)
    assert ds["vp"].values[0, 0, 1] == pytest.approx(0.75 * 3000.0, rel=REL)
    np.testing.assert_array_equal(ds["volumetric_strain_clamped_count"].values, [2, 1])
    np.testing.assert_array_equal(ds["clamped_low_count"].values, [1, 0])
    np.testing.assert_array_equal(ds["clamped_high_count"].values, [1, 1])
    np.testing.assert_array_equal(ds["density_capped_count"].values, [1, 1])  # e=-1.7 -> -1; e=-0.8
    assert ds.attrs["clamped_cells"] == 3
    assert ds.attrs["clamped_cells_low"] == 1 and ds.attrs["clamped_cells_high"] == 2
    assert ds.attrs["density_capped_cells"] == 2
    for name, var in list(ds.data_vars.items()) + list(ds.coords.items()):
        assert "units" in var.attrs and "long_name" in var.attrs, name
    assert ds["vp"].attrs["units"] == "m s-1" and ds["rho"].attrs["units"] == "kg m-3"


@pytest.mark.parametrize(
    ("fill", "expected"),
    [
        ("air", (0.0, 0.0, 0.0)),
        ("water", (1500.0, 0.0, 1000.0)),
        ("rock", (2000.0, 2000.0 / np.sqrt(3.0), 2000.0)),  # the top layer is "soft"
    ],
)
def test_masked_cells_stay_masked_and_are_filled(two_material_scene, fill, expected):
    sc = two_material_scene.replace(**{"rockphys.fill_above_surface": fill})
    eps, mat, mask = synthetic_strain()
    ds = rp.compute_model(strain_dataset(eps, mat, mask), sc)
    np.testing.assert_array_equal(ds["rock_mask"].values, mask)
    assert ds["rock_mask"].dtype == np.int8
    off = mask == 0
    for var, value in zip(("vp", "vs", "rho"), expected, strict=True):
        np.testing.assert_allclose(ds[var].values[off], value, rtol=REL)
        assert np.isfinite(ds[var].values).all()
    # no strain outside rock leaks into the clamping counts
    assert ds.attrs["fill_above_surface"] == fill
    np.testing.assert_array_equal(ds["material"].values[off], -1)


def test_gardner_density_option(two_material_scene):
    sc = two_material_scene.replace(**{"rockphys.density_law": "gardner", "rockphys.fill_above_surface": "rock"})
    eps, mat, mask = synthetic_strain()
    ds = rp.compute_model(strain_dataset(eps, mat, mask), sc)
    rock = mask == 1
    np.testing.assert_allclose(ds["rho"].values[rock], 310.0 * ds["vp"].values[rock] ** 0.25, rtol=REL)
    np.testing.assert_allclose(ds["rho"].values[mask == 0], 310.0 * 2000.0**0.25, rtol=REL)
    assert ds.attrs["density_law"] == "gardner" and ds.attrs["density_capped_cells"] == 0


def test_nan_strain_in_rock_is_refused(two_material_scene):
    eps, mat, mask = synthetic_strain()
    eps[0, 3, 3] = np.nan
    with pytest.raises(rp.InputError, match="volumetric_strain"):
        rp.compute_model(strain_dataset(eps, mat, mask), two_material_scene, source="s.nc")


def test_material_names_must_match(two_material_scene):
    eps, mat, mask = synthetic_strain()
    with pytest.raises(rp.InputError, match="material_names"):
        rp.compute_model(strain_dataset(eps, mat, mask, names="sand shale"), two_material_scene)


# ------------------------------------------------------------------ entry point


def test_entry_point_on_synthetic_strain_file(tmp_path, two_material_scene):
    scene_file = tmp_path / "scene.yaml"
    scene_file.write_text(yaml.safe_dump(two_material_scene.raw))
    eps, mat, mask = synthetic_strain()
    strain = tmp_path / "strain.nc"
    write_dataset(strain_dataset(eps, mat, mask), strain, stage="grid", scene=two_material_scene, realization=1)
    out = tmp_path / "model.nc"
    assert rp.main(["--scene", str(scene_file), "--input", str(strain), "--out", str(out)]) == 0
    ds = read_dataset(
        out,
        {
            "vp": rp.VarSpec("m s-1", ("throw", "z", "x")),
            "vs": rp.VarSpec("m s-1", ("throw", "z", "x")),
            "rho": rp.VarSpec("kg m-3", ("throw", "z", "x")),
            "rock_mask": rp.VarSpec("1", ("throw", "z", "x")),
            "volumetric_strain_clamped_count": rp.VarSpec("count", ("throw",)),
        },
    )
    assert ds.attrs["stage"] == "rockphys" and ds.attrs["realization"] == 1
    assert ds.attrs["clamped_cells"] == 3
    assert "strain.nc sha256:" in ds.attrs["inputs"]
    np.testing.assert_array_equal(ds["rock_mask"].values, mask)
    assert ds["z"].attrs["positive"] == "up"


def test_entry_point_refuses_bad_input(tmp_path, two_material_scene, capsys):
    scene_file = tmp_path / "scene.yaml"
    scene_file.write_text(yaml.safe_dump(two_material_scene.raw))
    eps, mat, mask = synthetic_strain()
    bad = strain_dataset(eps, mat, mask)
    bad["volumetric_strain"].attrs["units"] = "percent"
    write_dataset(bad, tmp_path / "strain.nc", stage="grid")
    out = tmp_path / "model.nc"
    rc = rp.main(["--scene", str(scene_file), "--input", str(tmp_path / "strain.nc"), "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert "volumetric_strain" in err and "strain.nc" in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_chain_with_grid_stage(tmp_path, scene):
    """strain.nc written by the grid stage is accepted and gives the undeformed model at throw 0."""
    from pipeline import grid as gm
    from pipeline import strain as sk

    x, z, r = sk.hexagonal_packing(240.0, 56.0, 2.0, 0.8, 1.0, seed=4)
    f = scene.fault
    xn, zn = sk.fault_displacement(x, z, f.x0, f.dip, 3.0)
    dem = gm.dem_dataset([0.0, 3.0], np.array([x, xn]), np.array([z, zn]), r, np.zeros(x.size, int))
    strain = gm.compute_strain(dem, scene)
    model = rp.compute_model(strain, scene)
    rock0 = model["rock_mask"].values[0] == 1
    np.testing.assert_allclose(model["vp"].values[0][rock0], 3000.0, rtol=1e-12)
    np.testing.assert_allclose(model["rho"].values[0][rock0], 2300.0, rtol=1e-12)
    assert (model["vp"].values[model["rock_mask"].values == 0] == 0.0).all()  # air
    # at throw 3 the velocity drops somewhere along the fault (dilation) and rises elsewhere
    vp1 = model["vp"].values[1][model["rock_mask"].values[1] == 1]
    assert vp1.min() < 3000.0 < vp1.max()


def test_cells_below_the_rock_extend_the_lowest_rock_cell(two_material_scene):
    eps, mat, mask = synthetic_strain()
    mask[:, 0, 3] = 0  # a window reaching under the particles in one column
    mask[:, 0:2, 4] = 0
    eps[mask == 0] = np.nan
    mat[mask == 0] = -1
    ds = rp.compute_model(strain_dataset(eps, mat, mask), two_material_scene)
    for var in ("vp", "vs", "rho"):
        v = ds[var].values
        np.testing.assert_array_equal(v[:, 0, 3], v[:, 1, 3])
        np.testing.assert_array_equal(v[:, 0, 4], v[:, 2, 4])
        np.testing.assert_array_equal(v[:, 1, 4], v[:, 2, 4])
        assert (v[:, 0, 3] > 0).all()  # never air under the rock
    np.testing.assert_array_equal(ds["extended_below_count"].values, [3, 3])
    np.testing.assert_array_equal(ds["rock_mask"].values, mask)  # still masked
    np.testing.assert_allclose(ds["vp"].values[:, -1, :], 0.0)  # air above


def test_below_rock_helper():
    rock = np.array([[0, 0, 1], [0, 1, 1], [1, 1, 0], [0, 0, 0]], dtype=bool)  # (z, x)
    below, lowest = rp.below_rock(rock)
    np.testing.assert_array_equal(lowest[0], [2, 1, 0])
    np.testing.assert_array_equal(below, [[1, 1, 0], [1, 0, 0], [0, 0, 0], [0, 0, 0]])
