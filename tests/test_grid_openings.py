"""Openings in the particle assembly (cracks, gaps) are not rock: not in the strain grid, and
given the scene's fill in the velocity model."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline import grid, rockphys
from pipeline import strain as sk

WIDTH, HEIGHT = 60.0, 30.0
SPACING = 2.0  # lattice spacing = disc diameter scale [m]
GAP = 6.0  # crack opening [m]
BASE, TOP = 6.0, 22.0  # the crack is open between these heights [m]


@pytest.fixture(scope="module")
def cracked(scene):
    """A jittered hexagonal packing (throw 0) and the same with a right block moved GAP to the right.

    The block is the right half between ``z = BASE`` and ``z = TOP``: the crack between it and
    the left half is buried, with whole packing below and above it (the discs above are not
    moved: a kinematic picture for the grid, not a mechanical one).
    """
    x, z, r = sk.hexagonal_packing(WIDTH, HEIGHT, SPACING, 0.9, 1.0, seed=5)
    right = (x > WIDTH / 2) & (z > BASE) & (z < TOP)
    x1 = np.where(right, x + GAP, x)
    dem = grid.dem_dataset([0.0, 1.0], np.stack([x, x1]), np.stack([z, z]), r, np.zeros(x.size, np.int64))
    sc = scene.replace(
        **{
            "domain.width": WIDTH + GAP,
            "domain.height": HEIGHT,
            "layers": [{"material": "rock", "top": HEIGHT}],
            "grid.spacing": 2.0,
            "grid.window": {"x_min": 0.0, "x_max": WIDTH + GAP, "z_min": 0.0, "z_max": HEIGHT},
            "fault.x0": 20.0,
            "snapshots.throws": [1.0],
            "fault.throw": 1.0,
            "acquisition.shots": {"first": 20.0, "last": 40.0, "count": 2},
            "acquisition.receivers": {"first": 4.0, "last": 60.0, "spacing": 4.0, "depth": 2.0},
        }
    )
    return sc, grid.compute_strain(dem, sc), (x, z, r, x1)


def test_dense_packing_has_no_openings(cracked):
    _, ds, (x, z, r, _) = cracked
    assert int(ds["open_cells"].values[0]) == 0
    frac = sk.opening_fraction(x, z, r, 0.0, 0.0, 2.0, 30, 15, 0.5 * r.min())
    assert frac[:, 1:-1].max() == 0.0  # pores are smaller than half a radius
    # beside the side walls the rows' half-spacing offsets leave a little space, never half a cell
    assert 0.0 < frac.max() < grid.MAX_OPEN_FRACTION


def test_crack_cells_are_not_rock(cracked):
    sc, ds, (x, z, r, x1) = cracked
    after = ds.isel(throw=1)
    xs = ds["x"].values
    # space farther than half a radius from both walls: between the wall discs' surfaces
    upper = (z > BASE) & (z < TOP)
    left_wall = (x + r)[upper & (x <= WIDTH / 2)].max()
    right_wall = (x1 - r)[upper & (x > WIDTH / 2)].min()
    open_cols = (xs - 1.0 >= left_wall + 0.45) & (xs + 1.0 <= right_wall - 0.45)  # wholly open columns
    assert open_cols.sum() >= 1
    rock = after["rock_mask"].values == 1
    interior = (ds["z"].values > BASE + 2.0) & (ds["z"].values < TOP - 2.0)
    assert not rock[np.ix_(interior, open_cols)].any()
    assert np.isnan(after["volumetric_strain"].values[np.ix_(interior, open_cols)]).all()
    # as many open cells as the crack holds (to a column on each side), none elsewhere
    n_open = int(after["open_cells"])
    rows = interior.sum()
    assert open_cols.sum() * rows <= n_open <= (open_cols.sum() + 2) * (rows + 4)
    far = (np.abs(xs - WIDTH / 2 - GAP / 2) > GAP) & (xs < WIDTH - GAP)
    assert rock[np.ix_(interior, far)].all()
    # before the opening, the same cells were rock
    assert (ds.isel(throw=0)["rock_mask"].values[np.ix_(interior, open_cols)] == 1).all()


def test_crack_walls_carry_the_opening_as_dilation(cracked):
    """Particles whose neighbourhood straddles the crack see it as positive volumetric strain."""
    _, ds, _ = cracked
    after = ds.isel(throw=1)
    xs = ds["x"].values
    eps = after["volumetric_strain"].values
    near = (np.abs(xs - WIDTH / 2 - GAP / 2) <= GAP / 2 + 3.0) & (np.abs(xs - WIDTH / 2 - GAP / 2) > GAP / 2)
    high = (ds["z"].values > BASE + 3.0) & (ds["z"].values < TOP - 3.0)
    far = (np.abs(xs - WIDTH / 2 - GAP / 2) > GAP / 2 + 8.0) & (xs < WIDTH - 4.0)
    assert np.nanmean(eps[np.ix_(high, near)]) > 0.1
    assert np.nanmax(np.abs(eps[np.ix_(high, far)])) < 1e-9  # rigid motion away from the crack


@pytest.mark.parametrize("fill", ["air", "water"])
def test_velocity_model_fills_the_crack(cracked, fill):
    sc, ds, _ = cracked
    sc = sc.replace(**{"rockphys.fill_above_surface": fill})
    model = rockphys.compute_model(ds, sc)
    after = model.isel(throw=1)
    crack = (after["rock_mask"].values == 0) & (ds.isel(throw=1)["open_fraction"].values > grid.MAX_OPEN_FRACTION)
    assert crack.sum() > 0
    vp_fill, _, rho_fill = rockphys.fill_values(sc)
    assert np.all(after["vp"].values[crack] == vp_fill)
    assert np.all(after["rho"].values[crack] == rho_fill)
    assert np.all(after["vp"].values[after["rock_mask"].values == 1] > 0)
    frac = float(after["volumetric_strain_clamped_fraction"])
    assert frac == pytest.approx(int(after["volumetric_strain_clamped_count"]) / int(after["rock_mask"].sum()))
