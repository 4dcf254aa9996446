"""NetCDF I/O: round trip, provenance, atomic writes, validation errors naming file and variable."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from pipeline.io import InputError, VarSpec, data_sha256, read_dataset, scene_from_file, write_dataset


def _dataset() -> xr.Dataset:
    rng = np.random.default_rng(0)
    return xr.Dataset(
        {
            "x": ("particle", rng.random(50), {"units": "m", "long_name": "disc centre x"}),
            "material": ("particle", np.zeros(50, np.int32), {"units": "1", "long_name": "material index"}),
        },
        coords={"particle": ("particle", np.arange(50), {"units": "1", "long_name": "particle index"})},
    )


def test_round_trip_values_units_provenance(tmp_path, scene):
    src = tmp_path / "input.nc"
    write_dataset(_dataset(), src, stage="pack", scene=scene, realization=0)
    out = tmp_path / "out.nc"
    write_dataset(_dataset(), out, stage="fault", scene=scene, realization=1, inputs=[src])
    ds = read_dataset(out, {"x": VarSpec("m", ("particle",)), "material": VarSpec("1")})
    np.testing.assert_array_equal(ds["x"].values, _dataset()["x"].values)
    assert ds["material"].dtype == np.int32
    assert ds["x"].attrs["long_name"] == "disc centre x"
    a = ds.attrs
    assert a["Conventions"] == "CF-1.10" and a["stage"] == "fault"
    assert a["scene_sha256"] == scene.sha256 and a["realization"] == 1 and a["seed"] == scene.seed_of(1)
    assert f"input.nc sha256:{data_sha256(src)}" == a["inputs"]
    assert "history" in a and "pipeline_version" in a
    assert scene_from_file(ds).sha256 == scene.sha256


def test_written_file_has_umask_permissions(tmp_path):
    import os
    import stat

    old = os.umask(0o022)
    try:
        path = write_dataset(_dataset(), tmp_path / "a.nc", stage="pack")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


def test_missing_units_refused_nothing_written(tmp_path):
    ds = _dataset()
    ds["x"].attrs.pop("units")
    with pytest.raises(ValueError, match="'x'.*units"):
        write_dataset(ds, tmp_path / "a.nc", stage="pack")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("exc", [KeyboardInterrupt, RuntimeError])
def test_interrupted_write_leaves_nothing(tmp_path, monkeypatch, exc):
    target = tmp_path / "a.nc"
    write_dataset(_dataset(), target, stage="pack")
    before = target.read_bytes()

    def broken(self, path, *args, **kwargs):
        with open(path, "wb") as fh:  # a partial file appears, then the write dies
            fh.write(b"CDF partial")
        raise exc("interrupted")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", broken)
    with pytest.raises(exc):
        write_dataset(_dataset(), target, stage="pack")
    with pytest.raises(exc):
        write_dataset(_dataset(), tmp_path / "new.nc", stage="pack")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.nc"]
    assert target.read_bytes() == before


def test_read_errors_name_file_and_variable(tmp_path):
    path = tmp_path / "f.nc"
    ds = _dataset()
    ds["x"].values[3] = np.nan
    write_dataset(ds, path, stage="pack")
    with pytest.raises(InputError, match=r"f\.nc.*'radius' is missing"):
        read_dataset(path, {"radius": VarSpec("m")})
    with pytest.raises(InputError, match=r"f\.nc.*'x' has units 'm', expected 'km'"):
        read_dataset(path, {"x": VarSpec("km")})
    with pytest.raises(InputError, match=r"'x' has dimensions"):
        read_dataset(path, {"x": VarSpec("m", ("throw", "particle"))})
    with pytest.raises(InputError, match=r"f\.nc.*'x' holds 1 NaN"):
        read_dataset(path, {"x": VarSpec("m")})
    assert np.isnan(read_dataset(path, {"x": VarSpec("m", allow_nan=True)})["x"].values[3])
    with pytest.raises(InputError, match="no such file"):
        read_dataset(tmp_path / "none.nc")
    (tmp_path / "junk.nc").write_text("not netcdf")
    with pytest.raises(InputError, match="junk.nc"):
        read_dataset(tmp_path / "junk.nc")
