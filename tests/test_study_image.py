"""The imaging knobs of the speed-against-accuracy study: plan, image misfit, axes."""

from __future__ import annotations

import re

import numpy as np
import pytest
import xarray as xr

from pipeline.study import _axes_for, image_misfit, load_study, plan_study
from tests.test_study import ROOT, _snakemake


def _image(dx: float, amplitude: float = 1.0, shift: float = 0.0) -> xr.DataArray:
    z = np.arange(0.0, 60.0 + dx / 2, dx)
    x = np.arange(0.0, 120.0 + dx / 2, dx)
    zz, xx = np.meshgrid(z, x, indexing="ij")
    values = amplitude * np.exp(-(((zz - 30.0 - shift) / 4.0) ** 2)) * (1.0 + 0.002 * xx)
    return xr.DataArray(values, dims=("z", "x"), coords={"z": z, "x": x})


def test_image_misfit_is_scale_free_compares_on_the_reference_grid_and_sees_a_shift():
    ref = [_image(1.0), _image(1.0)]
    assert image_misfit(ref, ref) == 0.0
    # another amplitude scale (grid spacing, number of shots): the same image
    assert image_misfit([_image(1.0, amplitude=7.0)], ref) == pytest.approx(0.0, abs=1e-12)
    # a coarser grid, resampled onto the reference's by linear interpolation: small
    coarse = image_misfit([_image(2.0)], ref)
    assert 0.0 < coarse < 0.05  # measured 0.035: linear interpolation of a 4 m wide reflector
    # a reflector 2 m off (half its width): a large misfit, larger than the resampling's
    shifted = image_misfit([_image(1.0, shift=2.0)], ref)
    assert shifted > 0.3 and shifted > 5 * coarse
    assert np.isnan(image_misfit([], ref))


def test_image_study_plans_one_seismic_run_per_seed(tmp_path):
    """The imaging knobs change only the image stage: one DEM and one seismic run per seed, an
    image run per setting and seed."""
    study = load_study(ROOT / "config" / "studies" / "demo_image.yaml")
    plan = plan_study(study, tmp_path)
    n = len(study.seeds)
    by_stage: dict[str, int] = {}
    for job in plan.jobs.values():
        by_stage[job.stage] = by_stage.get(job.stage, 0) + 1
    assert by_stage["fault"] == by_stage["seismic"] == n
    assert by_stage["image"] == n * len(plan.settings)
    ref, *others = plan.settings
    for setting in others:
        for k in range(n):
            assert setting.chains[k]["seismic"] is ref.chains[k]["seismic"]
            assert setting.chains[k]["image"] is not ref.chains[k]["image"]


def test_imaging_knob_is_plotted_as_migration_cost_against_image_misfit():
    sub = xr.Dataset(
        {
            "volumetric_strain_misfit": ("setting", [0.0, 0.0]),
            "trace_misfit": ("setting", [0.0, 0.0]),
            "image_misfit": ("setting", [0.1, 0.3]),
            "image_noise": ("setting", [0.05, 0.05]),
            "image_grid_point_updates": ("setting", [1e8, 1e7]),
            "grid_point_updates": ("setting", [1e9, 1e9]),
            "wall_time": ("setting", [10.0, 9.0]),
        }
    )
    assert _axes_for(sub, "volumetric_strain_misfit") == ("image_grid_point_updates", "image_misfit", "image_noise")
    seismic = sub.assign(trace_misfit=("setting", [0.2, 0.4]))
    assert _axes_for(seismic, "volumetric_strain_misfit")[1] == "trace_misfit"


@pytest.mark.slow
def test_image_study_dry_run(tmp_path):
    """`snakemake -n` of the shipped imaging study: its image jobs are planned, DEM and seismic once per seed."""
    proc = _snakemake(tmp_path, "results/studies/demo_image/study.nc", "-n")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    table = proc.stdout.split("Job stats:")[1].split("\n\n")[0]
    counts = {m[1]: int(m[2]) for m in re.finditer(r"^(\w+)\s+(\d+)$", table, re.M)}
    assert counts["fault"] == counts["seismic"] == 2 and counts["image"] == 2 * 5 and counts["study_sweep"] == 1
