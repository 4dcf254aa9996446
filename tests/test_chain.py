"""The default scene's chain on the CPU: pack -> fault -> grid, checked as physics.

The hanging wall moves down by the requested throw while the footwall stays; bonds break
only in the zone above the basement fault; the gridded strain is concentrated along the
fault (the DEM and strain default-scene checks). The default cover is in the shear-fault
regime (Pi 0.32): the fault metric finds a through-going inclined band on every seed, and
the rock-physics law clamps the volumetric strain of only a few rock cells.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from pipeline import grid, metrics, pack, regime, rockphys
from pipeline.fault import driver
from pipeline.io import write_dataset

from .conftest import DEFAULT_SCENE


@pytest.fixture(scope="module", params=[0, pytest.param(1, marks=pytest.mark.slow)], ids=["seed1", "seed2"])
def default_chain(request, tmp_path_factory, scene):
    realization = request.param
    folder = tmp_path_factory.mktemp("chain")
    d, p = scene.domain, scene.particles
    packing = pack.pack_discs(d.width, d.height, p.diameter_min, p.diameter_max, scene.seed_of(realization))
    packing_path = write_dataset(
        pack.packing_dataset(scene, packing),
        folder / "packing.nc",
        stage="pack",
        scene=scene,
        realization=realization,
        seed=scene.seed_of(realization),
    )
    dem_path = driver.run_fault(DEFAULT_SCENE, packing_path, folder / "dem.nc")
    return scene, dem_path, realization


def test_default_scene_hanging_wall_moves_by_the_throw(default_chain):
    scene, dem_path, realization = default_chain
    with xr.open_dataset(dem_path) as ds:
        x0, z0 = ds["x"].values[0], ds["z"].values[0]
        dz = ds["z"].values[-1] - z0
        broken = ds["broken_bonds"].values[-1] > 0
        assert ds["throw"].values[-1] == scene.snapshots.throws[-1]
        assert ds.attrs["realization"] == realization and ds.attrs["seed"] == scene.seed_of(realization)
    f, h = scene.fault, scene.domain.height
    hanging = x0 > f.x0 + h  # well inside the hanging wall, whatever way the fault propagates
    footwall = x0 < f.x0 - h
    assert hanging.sum() > 300 and footwall.sum() > 100
    assert np.median(dz[hanging]) == pytest.approx(-f.throw, rel=0.05)
    assert abs(np.median(dz[footwall])) < 0.05 * f.throw
    # bonds broke mostly in the zone above the basement fault: the discs there lose bonds
    # at least four times as often as elsewhere. Elsewhere they break in the hanging wall
    # that rides on its moving base (with the 1 s loading ramp, seed 1: 92 % of the discs
    # with a broken bond near the fault, 18.5 times as often; a sudden start: 88 %, 12.6)
    assert broken.sum() > 10
    near_fault = np.abs(x0 - f.x0) < 0.75 * h
    assert near_fault[broken].mean() >= 0.7
    assert broken[near_fault].mean() >= 4.0 * broken[~near_fault].mean()


def test_default_scene_strain_concentrates_along_the_fault(default_chain):
    scene, dem_path, _ = default_chain
    stats = grid.fault_band_statistic_from_dem(dem_path, scene, half_width=0.5 * scene.domain.height)
    assert stats["band_cells"] > 50 and stats["away_cells"] > 50
    assert stats["ratio_volumetric"] > 3.0, stats
    assert stats["ratio_shear"] > 3.0, stats
    assert math.isfinite(stats["band_shear"])


def test_default_scene_shear_faults(default_chain):
    """A through-going inclined band, a closed fault (little open space), few clamped cells."""
    scene, dem_path, _ = default_chain
    with xr.open_dataset(dem_path) as dem:
        dem = dem.load()
    strain = grid.compute_strain(dem, scene, source=str(dem_path))
    m = regime.measure(dem, strain, scene)
    assert m.regime == "shear_fault", m
    assert m.subsidence[-1] == pytest.approx(1.0, abs=0.05)
    last = strain.isel(throw=-1)
    fit = metrics.fit_fault_band(
        strain["x"].values,
        strain["z"].values,
        last["max_shear_strain"].values,
        scene.ensemble.threshold_max_shear_strain,
        scene.fault.dip_direction,
    )
    # inclined or steep: the cover of this small scene shears along a steep band (measured with
    # the Luding tangential cap and the 1 s loading ramp: 78.5 and 78.6 degrees at seeds 1 and 2,
    # band-fit bounds 64-94; 90.2 and 83.8 with a sudden start), not along the 60-degree
    # basement fault; overturned beyond 95 degrees would be a collapse, not a fault
    assert fit.ok and 55.0 <= fit.dip <= 95.0, fit
    assert fit.z_top - fit.z_bottom >= 0.8 * scene.domain.height  # through-going, base to surface
    model = rockphys.compute_model(strain, scene)
    assert float(model["volumetric_strain_clamped_fraction"].isel(throw=-1)) <= 0.01
