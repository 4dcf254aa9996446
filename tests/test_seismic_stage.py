"""Seismic stage end to end: CLI, shots.nc contract, SEG-Y round trip, guards, plot."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import segyio
import xarray as xr
import yaml
from devito import configuration

from pipeline.io import read_dataset
from pipeline.seismic.driver import main, simulate
from pipeline.seismic.model import FDModel, resample_model
from pipeline.seismic.plot import plot_gather
from pipeline.seismic.segy import COORD_SCALAR, SEGY_REVISION, segy_paths

configuration["log-level"] = "WARNING"

W, H, HC = 240.0, 60.0, 2.0  # demo domain and model cell size


def fault_model(throws=(0.0, 6.0, 12.0)) -> xr.Dataset:
    """A model.nc-like dataset: 60-degree fault at x0 = 90 m, hanging wall dropped by the throw,
    air (vp = vs = rho = 0) above it, a slow 12 m wide fault zone."""
    x = np.arange(HC / 2, W, HC)
    z = np.arange(HC / 2, H, HC)
    X, Z = np.meshgrid(x, z)
    shape = (len(throws), *X.shape)
    vp, rho, mask = np.zeros(shape), np.zeros(shape), np.zeros(shape, dtype=np.int8)
    xf = 90.0 + Z / np.tan(np.radians(60.0))
    for k, t in enumerate(throws):
        hw = X > xf
        rock = Z < np.where(hw, H - t, H)
        vp[k] = np.where(rock, np.where(np.abs(X - xf) < 6.0, 2600.0, 3000.0), 0.0)
        rho[k] = np.where(rock, 2300.0, 0.0)
        mask[k] = rock
    dims = ("throw", "z", "x")
    return xr.Dataset(
        {
            "vp": (dims, vp, {"units": "m s-1", "long_name": "P-wave velocity"}),
            "vs": (dims, vp / np.sqrt(3.0), {"units": "m s-1", "long_name": "S-wave velocity"}),
            "rho": (dims, rho, {"units": "kg m-3", "long_name": "density"}),
            "rock_mask": (dims, mask, {"units": "1", "long_name": "rock mask"}),
        },
        coords={
            "throw": ("throw", np.asarray(throws), {"units": "m", "long_name": "throw"}),
            "z": ("z", z, {"units": "m", "long_name": "height above the model base", "positive": "up"}),
            "x": ("x", x, {"units": "m", "long_name": "x"}),
        },
    )


@pytest.fixture(autouse=True)
def _operator_cache(tmp_path_factory, monkeypatch):
    """The stage's on-disk operator cache in a directory of this test session."""
    monkeypatch.setenv("FAULTDEM_OPERATOR_CACHE", str(tmp_path_factory.getbasetemp() / "operators"))


@pytest.fixture()
def model_path(tmp_path) -> Path:
    path = tmp_path / "model.nc"
    fault_model().to_netcdf(path)
    return path


def scene_file(tmp_path: Path, scene_dict: dict, **acq) -> Path:
    scene_dict["acquisition"].update({"record_length": 0.06, **acq})
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(scene_dict))
    return path


def test_stage_writes_shots_and_segy_round_trip(tmp_path, scene_dict, model_path):
    """Acoustic demo acquisition on a faulted model: shots.nc per contract, sources/receivers
    follow the subsided surface, SEG-Y files read back with segyio with the same samples and
    geometry (coordinates to 1 cm, offsets to 1 m, sample interval in us)."""
    scene = scene_file(tmp_path, scene_dict)
    out, segy_dir = tmp_path / "shots.nc", tmp_path / "segy"
    rc = main(["--scene", str(scene), "--input", str(model_path), "--out", str(out), "--segy", str(segy_dir)])
    assert rc == 0
    ds = read_dataset(out)  # time in seconds; xarray alone decodes the CF time coordinate
    assert ds["traces"].dims == ("shot", "component", "receiver", "time")
    assert ds.sizes["shot"] == 2 and ds.sizes["receiver"] == 56 and list(ds["component"].values) == ["pressure"]
    for name in ("traces", "source_x", "source_depth", "receiver_x", "receiver_depth", "wavelet", "time"):
        assert "units" in ds[name].attrs and "long_name" in ds[name].attrs
    assert ds.attrs["physics"] == "acoustic" and ds.attrs["throw"] == 12.0 and ds.attrs["stage"] == "seismic"
    # dt from the scene bound 1.25 vp0 = 3750 m/s (same for every realization), not the model max
    assert ds.attrs["dt"] == pytest.approx(112e-6) and ds.attrs["dt_vmax"] == 3750.0 and ds.attrs["vp_max"] == 3000.0
    assert ds.attrs["space_order"] == 4
    assert ds.attrs["resampled"] == 1  # 2 m model cells onto the 1 m FD grid
    # Devito's operator time apart from the one-off costs and the stage's own time
    a = ds.attrs
    assert 0 < a["operator_seconds"] <= a["wall_seconds"] <= a["stage_seconds"]
    assert a["operator_source"] in ("built", "cache", "in-process")
    for name in ("operator_build_seconds", "operator_compile_seconds", "operator_cache_load_seconds"):
        assert a[name] >= 0
    np.testing.assert_allclose(ds["source_x"], [60.0, 180.0])
    # footwall shot 2 m below the initial surface, hanging-wall shot 2 m below the dropped one
    np.testing.assert_allclose(ds["source_depth"], [2.0, 14.0])
    tr = ds["traces"].values
    assert np.isfinite(tr).all() and np.abs(tr).max() > 1e-3
    files = segy_paths(ds, segy_dir)
    assert len(files) == 2 and all(f.is_file() for f in files)
    dt_us = int(round(ds.attrs["dt"] * 1e6))
    for k, path in enumerate(files):
        with segyio.open(str(path), ignore_geometry=True) as f:
            assert f.tracecount == 56 and len(f.samples) == ds.sizes["time"]
            assert segyio.tools.dt(f) == pytest.approx(dt_us)
            assert f.bin[segyio.BinField.Interval] == dt_us
            np.testing.assert_array_equal(segyio.tools.collect(f.trace[:]), tr[k, 0].astype(np.float32))
            sx, sd = ds["source_x"].values[k], ds["source_depth"].values[k]
            for i in (0, 27, 55):
                h = f.header[i]
                scal = h[segyio.TraceField.SourceGroupScalar]
                assert scal == COORD_SCALAR
                assert h[segyio.TraceField.SourceX] / -scal == pytest.approx(sx, abs=0.01)
                assert h[segyio.TraceField.GroupX] / -scal == pytest.approx(ds["receiver_x"].values[i], abs=0.01)
                assert h[segyio.TraceField.offset] == round(ds["receiver_x"].values[i] - sx)
                esc = -h[segyio.TraceField.ElevationScalar]
                assert h[segyio.TraceField.SourceDepth] / esc == pytest.approx(sd, abs=0.01)
                assert -h[segyio.TraceField.ReceiverGroupElevation] / esc == pytest.approx(
                    ds["receiver_depth"].values[i], abs=0.01
                )
                assert h[segyio.TraceField.FieldRecord] == k + 1 and h[segyio.TraceField.TraceNumber] == i + 1
                assert h[segyio.TraceField.TRACE_SAMPLE_INTERVAL] == dt_us
            # the revision the headers claim: SEG-Y rev 1 (bytes 3501-3502 = 0x0100), fixed length
            assert (f.bin[segyio.BinField.SEGYRevision], f.bin[segyio.BinField.SEGYRevisionMinor]) == SEGY_REVISION
            assert SEGY_REVISION == (1, 0) and f.bin[segyio.BinField.TraceFlag] == 1
            assert f.bin[segyio.BinField.ExtendedHeaders] == 0 and f.bin[segyio.BinField.MeasurementSystem] == 1
            text = segyio.tools.wrap(f.text[0]).splitlines()
            assert text[38].startswith("C39 SEG Y REV1") and text[39].startswith("C40 END TEXTUAL HEADER")
        _check_with_obspy(path, ds, k)
    png = plot_gather(out, 1, tmp_path / "gather.png")
    assert png.is_file() and png.stat().st_size > 5000


def _check_with_obspy(path: Path, ds: xr.Dataset, k: int) -> None:
    """A second, independent SEG-Y reader (ObsPy) sees the same revision, samples and geometry."""
    from obspy.io.segy.segy import _read_segy

    segy = _read_segy(str(path), unpack_headers=True)
    assert segy.binary_file_header.seg_y_format_revision_number == 0x0100  # rev 1, as 2-byte field
    assert segy.binary_file_header.data_sample_format_code == 5
    assert segy.binary_file_header.number_of_data_traces_per_ensemble == ds.sizes["receiver"]
    assert len(segy.traces) == ds.sizes["receiver"]
    dt_us = int(round(ds.attrs["dt"] * 1e6))
    for i, trace in enumerate(segy.traces):
        h = trace.header
        assert h.sample_interval_in_ms_for_this_trace == dt_us  # ObsPy's name; the unit is us
        assert h.number_of_samples_in_this_trace == ds.sizes["time"]
        scal = -h.scalar_to_be_applied_to_all_coordinates
        assert h.source_coordinate_x / scal == pytest.approx(ds["source_x"].values[k], abs=0.01)
        assert h.group_coordinate_x / scal == pytest.approx(ds["receiver_x"].values[i], abs=0.01)
        np.testing.assert_array_equal(trace.data, ds["traces"].values[k, 0, i].astype(np.float32))


def test_stage_elastic_components_on_faulted_model(tmp_path, scene_dict, model_path):
    """Elastic with air above the subsided hanging wall, fluid-free solid, two components, a
    chosen throw: finite, non-zero traces; the S-wave v_min sets the recorded ppw."""
    scene = scene_file(tmp_path, scene_dict, physics="elastic", components=["vz", "pressure"], record_length=0.04)
    out = tmp_path / "shots.nc"
    rc = main(["--scene", str(scene), "--input", str(model_path), "--out", str(out), "--throw", "6"])
    assert rc == 0
    ds = xr.load_dataset(out)
    assert list(ds["component"].values) == ["vz", "pressure"] and ds.attrs["throw"] == 6.0
    assert ds.attrs["v_min"] == pytest.approx(2600.0 / np.sqrt(3.0))
    tr = ds["traces"].values
    assert np.isfinite(tr).all() and (np.abs(tr).max(axis=(0, 2, 3)) > 0).all()
    assert list(ds["component_units"].values) == ["m s-1", "1"]


def test_stage_refuses_coarse_grid_with_numbers(tmp_path, scene_dict, model_path, capsys):
    """Ricker 200 Hz on dx = 1 m: 5.2 ppw for vmin 2600 m/s at 500 Hz < 6: exit 2, one line,
    nothing written; --allow-coarse runs it."""
    scene = scene_file(tmp_path, scene_dict, peak_frequency=200.0, record_length=0.01)
    out = tmp_path / "shots.nc"
    rc = main(["--scene", str(scene), "--input", str(model_path), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and not out.exists()
    assert len(err.splitlines()) == 1 and "points per minimum wavelength" in err
    assert "5.20 points" in err and "min_points_per_wavelength = 6" in err
    rc = main(["--scene", str(scene), "--input", str(model_path), "--out", str(out), "--allow-coarse"])
    assert rc == 0 and xr.load_dataset(out).attrs["allow_coarse"] == 1


@pytest.mark.parametrize(
    ("change", "args", "needle"),
    [
        ("drop_vs", [], "'vs' is missing"),
        ("bad_units", [], "units"),
        ("nan", [], "NaN"),
        (None, ["--throw", "5"], "not 5 m"),
    ],
)
def test_stage_bad_input_exit_2(tmp_path, scene_dict, change, args, needle, capsys):
    """A model without vs, with wrong units, with NaN, or without the asked throw: exit 2."""
    ds = fault_model()
    if change == "drop_vs":
        ds = ds.drop_vars("vs")
    elif change == "bad_units":
        ds["vp"].attrs["units"] = "km s-1"
    elif change == "nan":
        ds["rho"][0, 0, 0] = np.nan
    path = tmp_path / "model.nc"
    ds.to_netcdf(path)
    out = tmp_path / "shots.nc"
    rc = main(["--scene", str(scene_file(tmp_path, scene_dict)), "--input", str(path), "--out", str(out), *args])
    err = capsys.readouterr().err
    assert rc == 2 and not out.exists() and needle in err, err


def test_resample_model_piecewise_and_surface():
    """2 m cells onto 1 m nodes: values of the containing cell, air kept, depth 0 at the initial
    surface, the surface of a subsided column found at the throw."""
    ds = fault_model().isel(throw=2)
    fdm = resample_model(ds["vp"].values, ds["vs"].values, ds["rho"].values, ds["x"].values, ds["z"].values, H, 1.0)
    assert fdm.vp.shape == (241, 61) and fdm.x0 == 0.0 and fdm.depth0 == 0.0
    assert fdm.air[200, 11] and not fdm.air[200, 12] and not fdm.air[20, 0]
    np.testing.assert_allclose(fdm.surface_depth([20.0, 200.0]), [0.0, 12.0])
    assert fdm.vmin("acoustic") == 2600.0 and fdm.vmax() == 3000.0
    # a node on a cell edge takes the cell below it: node depth 2 m is the second cell row
    cells = ds["vp"].values[::-1]  # top row first
    assert fdm.vp[30, 2] == cells[1, 15]


@dataclass(frozen=True)
class _Survey:
    """The acquisition fields :func:`simulate` reads (the default scene's, on a short record)."""

    shot_x: tuple = (40.0,)
    source_depth: float = 2.0
    receiver_x: tuple = (40.0, 60.0, 80.0, 120.0)
    receiver_depth: float = 2.0
    peak_frequency: float = 40.0
    record_length: float = 0.06
    components: tuple = ("pressure",)
    physics: str = "acoustic"
    dx: float = 1.0
    space_order: int = 4
    min_points_per_wavelength: float = 6.0
    absorbing_width: float = 20.0
    top: str = "free_surface"


@pytest.mark.parametrize("physics", ["acoustic", "elastic"])
def test_survey_under_air_equals_survey_without_air(physics):
    """A survey 2 m below the rock surface under 12 m of air (the subsided hanging wall of the
    default scene) records the direct wave and its surface ghost (one pulse at this depth)
    as the same survey 2 m below a flat free surface without air: peak amplitude within 1 %
    and peak time within one sample on every trace (measured: equal to float32 rounding,
    acoustic; 0.3 % and 0 samples, elastic). Sources and receivers measured from the last
    air node instead gave 2.1 times the amplitude."""
    survey, nx, rock, air = _Survey(physics=physics), 161, 41, 12
    traces, depths = [], []
    for n_air in (0, air):
        vp = np.full((nx, rock + n_air), 3000.0)
        rho = np.full(vp.shape, 2300.0)
        vp[:, :n_air] = rho[:, :n_air] = 0.0
        fdm = FDModel(vp, vp / np.sqrt(3.0), rho, 0.0, 0.0, 1.0, (1.0, 1.0))
        result = simulate(fdm, survey, vmax=3750.0)
        traces.append(result["traces"][0, 0])
        depths.append((result["source_depth"][0], result["receiver_depth"]))
    assert depths[1][0] == depths[0][0] + air and np.allclose(depths[1][1], depths[0][1] + air)
    for flat, under_air in zip(*traces, strict=True):
        assert abs(np.abs(under_air).max() / np.abs(flat).max() - 1) < 1e-2
        assert abs(int(np.argmax(np.abs(under_air))) - int(np.argmax(np.abs(flat)))) <= 1
