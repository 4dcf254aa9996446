"""Several realizations in one seismic process: each shots.nc has the bits of its run alone.

Two models of the demo fault (throws 6 m and 12 m, so the survey geometry and the air
differ) are run once each alone (``python -m pipeline.seismic``) and once in one batch
(``--batch``), which reads the scene and builds or loads the solver once; every variable
and every attribute but the volatile ones (times, wall clocks, how the operator was got,
the batch size) must be equal, which :func:`pipeline.io.data_sha256` checks.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline import ensemble, stages
from pipeline.config import ConfigError, scene_from_dict
from pipeline.io import InputError, data_sha256, is_volatile_attribute, section_sha256
from pipeline.seismic import driver
from pipeline.seismic.batching import realization_batches, realizations_per_process
from pipeline.seismic.driver import main
from tests.test_seismic_stage import fault_model, scene_file


@pytest.fixture(autouse=True)
def _operator_cache(tmp_path_factory, monkeypatch):
    """The stage's on-disk operator cache in a directory of this test session."""
    monkeypatch.setenv("FAULTDEM_OPERATOR_CACHE", str(tmp_path_factory.getbasetemp() / "operators"))


@pytest.fixture()
def models(tmp_path):
    paths = []
    for k, throw in enumerate((6.0, 12.0)):
        path = tmp_path / f"model{k}.nc"
        fault_model(throws=(throw,)).to_netcdf(path)
        paths.append(path)
    return paths


def test_batch_is_bitwise_identical_to_each_realization_alone(tmp_path, scene_dict, models):
    scene = scene_file(tmp_path, scene_dict)
    alone = []
    for k, model in enumerate(models):
        out = tmp_path / f"alone{k}.nc"
        driver._SOLVERS.clear()  # each alone in a fresh process: its solver built or loaded from the cache
        assert main(["--scene", str(scene), "--input", str(model), "--out", str(out), "--realization", str(k)]) == 0
        alone.append(out)
    batched = [tmp_path / f"batch{k}.nc" for k in range(len(models))]
    driver._SOLVERS.clear()
    argv = ["--batch", "--scene", str(scene), "--input", *map(str, models), "--out", *map(str, batched)]
    assert main([*argv, "--realization", "0", "1"]) == 0
    for k, (a, b) in enumerate(zip(alone, batched, strict=True)):
        assert data_sha256(a) == data_sha256(b)
        with xr.open_dataset(a) as da, xr.open_dataset(b) as db:
            assert np.array_equal(da["traces"].values, db["traces"].values)
            assert float(np.abs(db["traces"].values).max()) > 0  # the shots did record something
            assert db.attrs["seismic_batch_size"] == 2 and db.attrs["realization"] == k
            assert da.attrs["throw"] == db.attrs["throw"] == (6.0, 12.0)[k]
            assert {n for n in da.attrs if not is_volatile_attribute(n)} == {
                n for n in db.attrs if not is_volatile_attribute(n)
            }
    with xr.open_dataset(batched[0]) as d0, xr.open_dataset(batched[1]) as d1:
        # one solver for the batch: the second realization reuses the first one's Operator
        assert d1.attrs["operator_source"] == "in-process" and d1.attrs["operator_cache_load_seconds"] == 0.0
        assert not np.array_equal(d0["traces"].values, d1["traces"].values)  # two different models


def test_batch_refuses_bad_input_before_any_shot(tmp_path, scene_dict, models, capsys):
    """Mismatched --input/--out, an output named twice, or one bad model: exit 2, one line, no file."""
    scene = scene_file(tmp_path, scene_dict)
    outs = [tmp_path / "a.nc", tmp_path / "b.nc"]
    base = ["--batch", "--scene", str(scene), "--input", *map(str, models)]
    assert main([*base, "--out", str(outs[0])]) == 2
    assert "--input names 2 model files but --out 1" in capsys.readouterr().err
    assert main([*base, "--out", str(outs[0]), str(outs[0])]) == 2
    assert "named twice" in capsys.readouterr().err
    bad = fault_model(throws=(12.0,))
    bad["rho"][0, 0, 0] = np.nan
    bad.to_netcdf(tmp_path / "bad.nc")
    driver._SOLVERS.clear()
    argv = ["--batch", "--scene", str(scene), "--input", str(models[0]), str(tmp_path / "bad.nc")]
    assert main([*argv, "--out", *map(str, outs)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "bad.nc" in err and "NaN" in err
    assert not any(p.exists() for p in outs)


@pytest.mark.parametrize("fails", ["before its shots", "in its shots"])
def test_batch_writes_finished_realizations_when_a_later_one_fails(tmp_path, scene_dict, models, monkeypatch, fails):
    """A realization's file is written from the next one's first shot on; when the next one
    fails, before its shots or in them, the finished file is still written whole (and the
    failed one's is not)."""
    scene = scene_file(tmp_path, scene_dict)
    outs = [tmp_path / "a.nc", tmp_path / "b.nc"]
    simulate, calls = driver.simulate, []

    def failing(fdm, acq, **kwargs):
        calls.append(fdm)
        if len(calls) == 2 and fails == "before its shots":
            raise ValueError("a source outside the region of interest")
        if len(calls) == 2:
            kwargs["before_shots"]()  # the first file's write starts, then a shot fails
            raise FloatingPointError("pressure traces hold NaN/inf: unstable run")
        return simulate(fdm, acq, **kwargs)

    monkeypatch.setattr(driver, "simulate", failing)
    driver._SOLVERS.clear()
    argv = ["--batch", "--scene", str(scene), "--input", *map(str, models), "--out", *map(str, outs)]
    if fails == "before its shots":
        assert main(argv) == 2  # a ConfigError naming the acquisition
    else:
        with pytest.raises(FloatingPointError):
            main(argv)
    assert not outs[1].exists()
    with xr.open_dataset(outs[0]) as ds:
        assert ds.sizes["shot"] == 2 and float(np.abs(ds["traces"].values).max()) > 0


def test_realizations_per_process_groups_consecutive_realizations(scene_dict):
    scene_dict["realizations"]["seeds"] = list(range(1, 6))
    assert realizations_per_process(scene_from_dict(scene_dict)) == 8  # the schema's default
    assert realization_batches(scene_from_dict(scene_dict)) == [[0, 1, 2, 3, 4]]
    scene_dict["acquisition"]["realizations_per_process"] = 2
    assert realization_batches(scene_from_dict(scene_dict)) == [[0, 1], [2, 3], [4]]
    scene_dict["acquisition"]["realizations_per_process"] = 1
    assert realization_batches(scene_from_dict(scene_dict)) == [[0], [1], [2], [3], [4]]


def test_realizations_per_process_is_validated(scene_dict):
    for bad in (0, 2.0, "all"):
        scene_dict["acquisition"]["realizations_per_process"] = bad
        with pytest.raises(ConfigError, match="acquisition.realizations_per_process"):
            scene_from_dict(scene_dict)


def test_grouping_key_is_in_no_slice_and_no_section_digest(scene_dict):
    """Regrouping changes no slice and no recorded digest; any other acquisition key does."""
    scene = scene_from_dict(scene_dict)
    regrouped = scene.replace(**{"acquisition.realizations_per_process": 3})
    moved = scene.replace(**{"acquisition.dx": 0.8})
    for name, k in (("seismic", 1), ("report", None)):
        assert stages.slice_of(regrouped, name, k) == stages.slice_of(scene, name, k)
        assert stages.slice_of(moved, name, k) != stages.slice_of(scene, name, k)
    for section in ("acquisition", "*"):
        assert section_sha256(regrouped, section) == section_sha256(scene, section)
        assert section_sha256(moved, section) != section_sha256(scene, section)
    assert scene.raw["acquisition"]["realizations_per_process"] == 8  # the scene itself keeps it
    # the ensemble accepts shots.nc of a regrouped scene, not of another survey
    ensemble._check_scenes([(Path("shots.nc"), "seismic", regrouped.raw)], scene)
    with pytest.raises(InputError, match="'acquisition' differs"):
        ensemble._check_scenes([(Path("shots.nc"), "seismic", moved.raw)], scene)
