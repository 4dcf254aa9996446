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


def _xarray_digest(path) -> str:
    """The data digest from xarray's raw view of the file (``decode_cf=False``): the reference."""
    import hashlib

    from pipeline.io import _attr_text, is_volatile_attribute

    digest = hashlib.sha256()
    with xr.open_dataset(path, engine="netcdf4", decode_cf=False, mask_and_scale=False, decode_times=False) as ds:
        for name in sorted(map(str, ds.variables)):
            var = ds.variables[name]
            values = np.ascontiguousarray(var.values)
            digest.update(f"{name}|{var.dims}|{values.dtype.str}|{values.shape}|".encode())
            digest.update(repr(sorted((k, _attr_text(v)) for k, v in var.attrs.items())).encode())
            digest.update(repr(values.tolist()).encode() if values.dtype.kind == "O" else values.tobytes())
        digest.update(
            repr(sorted((k, _attr_text(v)) for k, v in ds.attrs.items() if not is_volatile_attribute(k))).encode()
        )
    return digest.hexdigest()


def test_data_digest_reads_what_xarray_reads(tmp_path, scene):
    """The netCDF4 digest equals xarray's raw view: strings, scalars, fill values, packed ints, time stamps."""
    ds = _dataset()
    ds["component"] = ("component", np.array(["pressure", "vz"]), {"units": "1", "long_name": "component"})
    ds["scale"] = ((), 2.5, {"units": "m", "long_name": "a scalar"})
    ds["masked"] = ("particle", np.where(np.arange(50) % 7 == 0, np.nan, 1.0), {"units": "1", "long_name": "m"})
    ds["masked"].encoding["_FillValue"] = -999.0
    ds["packed"] = ("particle", np.linspace(0, 1, 50), {"units": "1", "long_name": "packed"})
    ds["packed"].encoding.update(dtype="int16", scale_factor=1e-3, _FillValue=-1)
    path = write_dataset(ds, tmp_path / "mixed.nc", stage="pack", scene=scene, realization=0)
    assert data_sha256(path) == _xarray_digest(path)
    again = write_dataset(ds, tmp_path / "again.nc", stage="pack", scene=scene, realization=0)
    assert data_sha256(again) == data_sha256(path)  # creation time and history are volatile
    ds["x"][3] += 1e-12
    changed = write_dataset(ds, tmp_path / "changed.nc", stage="pack", scene=scene, realization=0)
    assert data_sha256(changed) != data_sha256(path)
