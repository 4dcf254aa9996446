"""The speed-against-accuracy study: misfits, noise floors, caching, validation, a tiny sweep."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr
import yaml

from pipeline import stages
from pipeline.config import ConfigError, scene_from_dict
from pipeline.study import (
    find_study_files,
    load_study,
    noise_floor,
    plan_study,
    plot_pareto,
    relative_misfit,
    trace_misfit,
    write_study_report,
)

from .conftest import ROOT


def _field(values: np.ndarray, x: np.ndarray, z: np.ndarray) -> xr.DataArray:
    return xr.DataArray(values, dims=("z", "x"), coords={"z": z, "x": x})


def test_relative_misfit_same_grid_and_nan_cells():
    x, z = np.arange(10.0), np.arange(5.0)
    ref = _field(np.ones((5, 10)), x, z)
    f = ref.copy() * 1.1
    assert relative_misfit(f, ref) == pytest.approx(0.1, rel=1e-12)
    f[0, 0] = np.nan  # cells valid in only one field are left out
    assert relative_misfit(f, ref) == pytest.approx(0.1, rel=1e-12)
    assert relative_misfit(ref, ref) == 0.0


def test_relative_misfit_interpolates_a_coarser_grid():
    xf, zf = np.linspace(0, 10, 41), np.linspace(0, 5, 21)
    xc, zc = np.linspace(0, 10, 11), np.linspace(0, 5, 6)
    linear = lambda x, z: 2.0 + 0.3 * x[None, :] - 0.2 * z[:, None]  # noqa: E731
    ref = _field(linear(xf, zf), xf, zf)
    coarse = _field(linear(xc, zc), xc, zc)
    # a linear field is reproduced exactly by linear interpolation
    assert relative_misfit(coarse, ref) < 1e-12


def test_noise_floor_matches_independent_gaussian_noise():
    rng = np.random.default_rng(3)
    x, z = np.arange(200.0), np.arange(100.0)
    sigma, n = 0.2, 8
    fields = [_field(1.0 + sigma * rng.standard_normal((100, 200)), x, z) for _ in range(n)]
    expected = sigma * np.sqrt(1 / 4 + 1 / n)  # field norm is 1 per cell
    assert noise_floor(fields, 4) == pytest.approx(expected, rel=0.05)
    # and it is what two independent ensembles actually show
    other = [_field(1.0 + sigma * rng.standard_normal((100, 200)), x, z) for _ in range(4)]
    mean = lambda fs: xr.concat(fs, "r").mean("r")  # noqa: E731
    assert relative_misfit(mean(other), mean(fields)) == pytest.approx(expected, rel=0.05)


def test_trace_misfit_resamples_time_axes():
    t_ref = np.linspace(0.0, 1.0, 501)
    t_coarse = np.linspace(0.0, 1.0, 201)
    signal = lambda t: np.sin(2 * np.pi * 3 * t)[None, None, None, :] * np.ones((2, 1, 4, 1))  # noqa: E731
    reference = [(t_ref, signal(t_ref)), (t_ref, signal(t_ref))]
    same = trace_misfit([(t_coarse, signal(t_coarse))], reference)
    assert same < 2e-3  # linear interpolation error of a 3 Hz sine sampled at 200 Hz
    half = trace_misfit([(t_ref, 0.5 * signal(t_ref))], reference)
    assert half == pytest.approx(0.5, rel=1e-12)


def test_slice_key_depends_only_on_upstream_sections(scene):
    grid_change = scene.replace(**{"grid.spacing": 4.0})
    assert stages.slice_key(scene, "fault", 0) == stages.slice_key(grid_change, "fault", 0)
    assert stages.slice_key(scene, "grid", 0) != stages.slice_key(grid_change, "grid", 0)
    dt_change = scene.replace(**{"numerics.dt_safety": 0.05})
    assert stages.slice_key(scene, "pack", 0) == stages.slice_key(dt_change, "pack", 0)
    assert stages.slice_key(scene, "fault", 0) != stages.slice_key(dt_change, "fault", 0)
    assert stages.slice_key(scene, "fault", 0) != stages.slice_key(scene, "fault", 1)  # another seed
    vp_change = scene.replace(**{"materials.rock.vp0": 3300.0})  # rock physics only
    assert stages.slice_key(scene, "grid", 0) == stages.slice_key(vp_change, "grid", 0)
    assert stages.slice_key(scene, "rockphys", 0) != stages.slice_key(vp_change, "rockphys", 0)


def test_plan_shares_upstream_jobs(tmp_path):
    """A grid knob reuses the reference's DEM jobs; a DEM knob does not; every setting has its ensemble."""
    study = load_study(ROOT / "config" / "studies" / "demo_grid_seismic.yaml")
    plan = plan_study(study, tmp_path)
    ref, *others = plan.settings
    n = len(study.seeds)
    for setting in others:
        for k in range(n):
            assert setting.chains[k]["fault"] is ref.chains[k]["fault"]
        assert setting.ensemble is not ref.ensemble
    by_stage = {}
    for job in plan.jobs.values():
        by_stage[job.stage] = by_stage.get(job.stage, 0) + 1
    assert by_stage["pack"] == by_stage["fault"] == n  # every knob is downstream of the DEM
    assert by_stage["ensemble"] == len(plan.settings)
    assert all(job.folder.parent == tmp_path for job in plan.jobs.values())


def test_shipped_studies_validate():
    for path in sorted((ROOT / "config" / "studies").glob("*.yaml")):
        study = load_study(path)
        assert study.settings and len(study.seeds) >= 2


def test_study_files_of_two_folders_and_a_name_given_twice(tmp_path):
    """The workflow's and the working directory's studies: a folder listed twice or missing is
    skipped, and two files of one name are refused, naming both."""
    shipped, local = tmp_path / "shipped", tmp_path / "local"
    shipped.mkdir()
    local.mkdir()
    (shipped / "b.yaml").write_text("{}")
    (shipped / "a.yaml").write_text("{}")
    (local / "c.yaml").write_text("{}")
    found = find_study_files([shipped, shipped, local, tmp_path / "missing"])
    assert list(found) == ["a", "b", "c"]
    assert found["c"] == local / "c.yaml"
    (local / "a.yaml").write_text("{}")
    with pytest.raises(ConfigError, match=r"local/a\.yaml: a study named 'a' exists already \(.*shipped/a\.yaml\)"):
        find_study_files([shipped, local])


def test_study_refusals_name_the_key(tmp_path):
    base = {
        "name": "s",
        "scene": str(ROOT / "config" / "config.yaml"),
        "seeds": [1, 2],
        "reference": {},
        "knobs": {"dt": {"settings": [{"numerics.dt_safety": -1.0}]}},
    }
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(base))
    with pytest.raises(ConfigError, match=r"knobs\.dt\.settings\.0.*numerics\.dt_safety"):
        load_study(path)
    base["seeds"] = [1]
    path.write_text(yaml.safe_dump(base))
    with pytest.raises(ConfigError, match="seeds"):
        load_study(path)
    path.write_text("knobs: [unclosed\n")
    with pytest.raises(ConfigError, match="s.yaml: not valid YAML"):
        load_study(path)


def tiny_scene(scene_dict: dict) -> dict:
    """A few hundred discs, 3 m of throw: the whole chain in seconds."""
    d = scene_dict
    d["name"] = "tiny"
    d["domain"] = {"width": 60.0, "height": 20.0}
    d["layers"] = [{"material": "rock", "top": 20.0}]
    d["fault"]["x0"] = 25.0
    d["fault"]["throw"] = 3.0
    d["snapshots"]["throws"] = [1.5, 3.0]
    d["grid"]["window"] = {"x_min": 0.0, "x_max": 60.0, "z_min": 0.0, "z_max": 20.0}
    d.pop("acquisition")
    d["outputs"] = ["packing", "dem", "strain", "model"]
    return d


def _snakemake(workdir, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "snakemake", "-s", str(ROOT / "Snakefile"), *args, "--cores", "2"]
        + ["--directory", str(workdir), "--configfile", str(ROOT / "config" / "config.yaml")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=1800,
    )


def test_acquisition_study_plans_one_dem_run_per_seed(tmp_path):
    """Settings that differ only in `acquisition` share the pack, DEM, grid and rock-physics jobs."""
    studies = tmp_path / "config" / "studies"
    studies.mkdir(parents=True)
    (studies / "acq.yaml").write_text(
        yaml.safe_dump(
            {
                "name": "acq",
                "scene": str(ROOT / "config" / "config.yaml"),
                "seeds": [1, 2, 3],
                "upto": "shots",
                "reference": {"acquisition.dx": 0.5},
                "knobs": {"dx": {"settings": [{"acquisition.dx": 1.0}, {"acquisition.dx": 2.0}]}},
            }
        )
    )
    proc = _snakemake(tmp_path, "results/studies/acq/study.nc", "-n")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    table = proc.stdout.split("Job stats:")[1].split("\n\n")[0]
    counts = {m[1]: int(m[2]) for m in re.finditer(r"^(\w+)\s+(\d+)$", table, re.M)}
    assert counts["pack"] == counts["fault"] == counts["grid"] == counts["rockphys"] == 3
    assert counts["seismic"] == 3 * 3 and counts["ensemble"] == 3 and counts["study_sweep"] == 1


@pytest.mark.slow
def test_tiny_sweep_end_to_end(tmp_path, scene_dict):
    scene_file = tmp_path / "tiny.yaml"
    scene_file.write_text(yaml.safe_dump(tiny_scene(scene_dict)))
    scene_from_dict(yaml.safe_load(scene_file.read_text()))
    studies = tmp_path / "config" / "studies"
    studies.mkdir(parents=True)
    (studies / "tiny_dt.yaml").write_text(
        yaml.safe_dump(
            {
                "name": "tiny_dt",
                "scene": str(scene_file),
                "seeds": [1, 2],
                "upto": "model",
                "reference": {"numerics.dt_safety": 0.1},
                "knobs": {
                    "dt_safety": {"settings": [{"numerics.dt_safety": 0.2}]},
                    "grid_spacing": {"settings": [{"grid.spacing": 4.0}]},
                },
            }
        )
    )
    proc = _snakemake(tmp_path, "results/studies/tiny_dt/study.nc")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    ds = xr.open_dataset(tmp_path / "results" / "studies" / "tiny_dt" / "study.nc")
    assert list(ds["knob"].values) == ["reference", "dt_safety", "grid_spacing"]
    ref = ds.isel(setting=0)
    assert float(ref["volumetric_strain_misfit"]) == 0.0
    assert float(ref["vp_misfit"]) == 0.0
    assert np.isfinite(ds["volumetric_strain_noise"].values).all()
    # a larger time step means fewer steps; a grid knob reuses the reference's DEM runs
    steps = ds["particle_steps"].values
    assert steps[1] < 0.6 * steps[0] and steps[2] == steps[0]
    assert float(ds["dem_wall_time"].values[2]) == pytest.approx(float(ds["dem_wall_time"].values[0]))
    assert (ds["wall_time"].values > 0).all() and (ds["peak_memory"].values > 1e7).all()
    plots = tmp_path / "results" / "studies" / "tiny_dt" / "plots"
    assert sorted(p.name for p in plots.glob("*.png")) == ["pareto_dt_safety.png", "pareto_grid_spacing.png"]
    # the study's own page, and the figures again with another prefix
    paths = plot_pareto(ds, tmp_path / "again")
    assert all(p.stat().st_size > 1000 for p in paths)
    page = write_study_report(ds, paths, tmp_path / "again").read_text()
    assert "pareto_dt_safety.png" in page and "dt_safety=0.2" in page and "http" not in page
    # a rerun with nothing changed plans nothing
    again = _snakemake(tmp_path, "results/studies/tiny_dt/study.nc", "-n")
    assert "Nothing to be done" in again.stdout + again.stderr
