"""The report's seismic-image section and its planning: made exactly when the scene asks for `image`.

Without `image` the report has none of it: tests/test_report.py checks that such a report's
folder holds exactly the figures of the figure registry.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from pipeline import report, stages
from pipeline.image import ensemble as image_ensemble
from pipeline.io import write_dataset
from pipeline.report.images import image_sections
from tests.test_ensemble import write_realization
from tests.test_report import _check_self_contained, small_ensemble  # noqa: F401 - a fixture

IMAGE_PANELS = ("image_realizations.png", "image_mean.png", "image_std.png")


def _images_of(folder, scene, strain_files) -> list:
    """image.nc of every realization: reflectors every 20 m, offset by the throw across the
    realization's DEM fault line (from its strain.nc), so that the fault metrics have a fault."""
    out = []
    height = scene.domain.height
    for path in strain_files:
        strain = xr.load_dataset(path)
        throw = float(strain["throw"].values[-1])
        dem = image_ensemble.dem_fault(strain, throw, height, scene.ensemble.threshold_max_shear_strain)
        xs = np.asarray(strain["x"].values, dtype=float)
        depth = np.sort(height - np.asarray(strain["z"].values, dtype=float))
        zz, xx = np.meshgrid(depth, xs, indexing="ij")
        zm = float(np.mean(dem["depth"][dem["rows"]]))
        side = 1.0 if scene.fault.dip_direction == "right" else -1.0
        hanging = side * (xx - (dem["x"] + dem["slope"] * (zz - zm))) > 0
        shifted = zz - np.where(hanging, throw, 0.0)
        img = np.cos(2.0 * math.pi * shifted / 20.0)
        ds = xr.Dataset(
            {"image": (("throw", "z", "x"), img[None].astype(np.float32), {"units": "1", "long_name": "image"})},
            coords={
                "throw": ("throw", [throw], {"units": "m", "long_name": "throw"}),
                "z": ("z", depth, {"units": "m", "long_name": "depth", "positive": "down"}),
                "x": ("x", xs, {"units": "m", "long_name": "x"}),
            },
        )
        k = int(strain.attrs["realization"])
        out.append(write_dataset(ds, folder / f"r{k}" / "image.nc", stage="image", scene=scene, realization=k))
    return out


def _image_ensemble_file(folder, scene, strains) -> tuple:
    images = _images_of(folder, scene, strains)
    path = folder / "image_ensemble.nc"
    args = ["--images", *map(str, images), "--strains", *map(str, strains), "--out", str(path)]
    scene_path = folder / "scene_images.yaml"
    scene_path.write_text(scene.to_yaml())
    assert image_ensemble.main(["--scene", str(scene_path), *args]) == 0
    return path


def test_image_section_shows_every_realization_mean_std_and_metrics(tmp_path, scene):
    scene2 = scene.replace(**{"realizations.seeds": [3, 4]})
    strains = [
        p
        for k in range(2)
        for p in write_realization(tmp_path, scene2, k, 60.0, shots=False, dem=False)
        if p.name == "strain.nc"
    ]
    path = _image_ensemble_file(tmp_path, scene2, strains)
    ie = xr.load_dataset(path)
    assert ie["image"].dims == ("realization", "throw", "z", "x") and ie.sizes["realization"] == 2
    assert np.isfinite(ie["fault_x_dem"].values).all() and np.isfinite(ie["fault_dip_image"].values).all()
    out = tmp_path / "rep"
    out.mkdir()
    text, toc = image_sections(path, out)
    assert {p.name for p in out.iterdir()} == set(IMAGE_PANELS)
    for anchor in ("image_realizations", "image_mean", "image_std", "image_metrics"):
        assert f'id="{anchor}"' in text and anchor in dict(toc), anchor
    for png in IMAGE_PANELS:
        assert f'src="{png}"' in text
    for must in ("x DEM [m]", "dip image [deg]", "mean ± std", "realizations 0 to 1 of 2"):
        assert must in text, must
    for k in range(2):  # one row per realization, with its DEM fault x
        assert f"{ie['fault_x_dem'].values[k]:.4g}" in text


@pytest.mark.slow  # the whole report: ~100 s on the shared 2-core sandbox
def test_report_with_images_shows_the_image_panels(tmp_path, small_ensemble):  # noqa: F811
    scene3, scene_path, ens_path, files = small_ensemble
    strains = sorted((p for p in files if p.name == "strain.nc"), key=str)
    ie_path = _image_ensemble_file(tmp_path, scene3, strains)
    out = tmp_path / "report"
    rc = report.main(
        ["--scene", str(scene_path), "--input", str(ens_path), "--out", str(out), "--image-ensemble", str(ie_path)]
        + list(map(str, files))
    )
    assert rc == 0
    local = set(_check_self_contained(out / "index.html"))
    assert set(IMAGE_PANELS) <= local
    page = (out / "index.html").read_text()
    for anchor in ("image_realizations", "image_mean", "image_std", "image_metrics"):
        assert f'id="{anchor}"' in page and f'href="#{anchor}"' in page, anchor


def test_image_planned_only_when_requested(scene):
    """The registry's plan: `image` brings the image ensemble and the report reads it; without
    `image` no image stage, no image ensemble, and the report reads nothing image-related."""
    with_image = scene.replace(outputs=["shots", "image", "ensemble", "report"])
    planned = {s.name for s in stages.stages_in(with_image)}
    assert {"image", "image_ensemble", "report"} <= planned
    assert "image_ensemble" in stages.requested_products(with_image)
    assert "image_ensemble" in stages.inputs_of("report", with_image)
    assert "image_ensemble" not in stages.PRODUCTS  # not a scene output of its own
    without = scene.replace(outputs=["shots", "ensemble", "report"])
    planned = {s.name for s in stages.stages_in(without)}
    assert not planned & {"image", "image_ensemble"}
    assert not {"image", "image_ensemble"} & set(stages.upstream_of("report", without))
    assert not any(p.startswith("image") for p in stages.requested_products(without))
