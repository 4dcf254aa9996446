"""Stage ``vtk``: DEM snapshots as a VTK time series, written with meshio, read back with VTK.

The reader is the ``vtk`` package's own XML reader (``vtkXMLUnstructuredGridReader``), not
meshio, so the files are checked by a different implementation than the one that wrote them.
The snapshots follow a homogeneous deformation ``x = F X`` of a hexagonal packing, whose
per-particle strain is known exactly (``det F - 1`` and the Green-Lagrange shear).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
import yaml

from pipeline import grid as gm
from pipeline import strain as sk
from pipeline import vtk as pv
from pipeline.io import write_dataset

from .conftest import DEFAULT_SCENE

vtk = pytest.importorskip("vtk")
from vtk.util.numpy_support import vtk_to_numpy  # noqa: E402

THROWS = (0.0, 1.0, 2.0)


def deformation(step: int) -> np.ndarray:
    """Deformation gradient of snapshot ``step``: stretch x, shorten z, shear."""
    a = 0.01 * step
    return np.array([[1.0 + a, 0.5 * a], [0.0, 1.0 - 0.5 * a]])


@pytest.fixture(scope="module")
def dem_path(tmp_path_factory, scene):
    x0, z0, r = sk.hexagonal_packing(40.0, 20.0, 2.0, 0.8, 1.0, seed=7)
    xs, zs = [], []
    for k in range(len(THROWS)):
        f = deformation(k)
        xs.append(f[0, 0] * x0 + f[0, 1] * z0)
        zs.append(f[1, 0] * x0 + f[1, 1] * z0)
    ds = gm.dem_dataset(THROWS, np.array(xs), np.array(zs), r, np.zeros(r.size, np.int32))
    n = r.size
    broken = np.zeros((len(THROWS), n), np.int32)
    broken[1, :5] = 1
    broken[2, :5] = 2
    vel = np.full((len(THROWS), n), 0.25)
    ds["broken_bonds"] = (("throw", "particle"), broken, {"units": "1", "long_name": "bonds of the disc broken"})
    ds["vx"] = (("throw", "particle"), vel, {"units": "m s-1", "long_name": "disc velocity x"})
    ds["vz"] = (("throw", "particle"), -vel, {"units": "m s-1", "long_name": "disc velocity z"})
    out = tmp_path_factory.mktemp("vtk") / "dem.nc"
    return write_dataset(ds, out, stage="fault", scene=scene, realization=0)


def read_vtu(path):
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    grid = reader.GetOutput()
    pd = grid.GetPointData()
    data = {pd.GetArrayName(i): vtk_to_numpy(pd.GetArray(i)) for i in range(pd.GetNumberOfArrays())}
    return vtk_to_numpy(grid.GetPoints().GetData()), grid.GetNumberOfCells(), data


def test_series_read_back_by_vtk_with_exact_strain(dem_path, tmp_path):
    out = tmp_path / "vtk"
    assert pv.main(["--scene", str(DEFAULT_SCENE), "--input", str(dem_path), "--out", str(out)]) == 0
    collection = ET.parse(out / pv.PVD_NAME).getroot()
    assert collection.get("type") == "Collection"
    entries = collection.find("Collection").findall("DataSet")
    assert [float(e.get("timestep")) for e in entries] == list(THROWS)
    x0 = None
    for k, entry in enumerate(entries):
        points, ncells, data = read_vtu(out / entry.get("file"))
        if x0 is None:
            x0 = points.copy()
        n = points.shape[0]
        assert ncells == n and points.shape == (n, 3)
        np.testing.assert_array_equal(points[:, 1], 0.0)  # the x-z section, z up
        np.testing.assert_allclose(data["displacement"], points - x0, atol=1e-12)
        f = deformation(k)
        ref = np.c_[x0[:, 0], x0[:, 2]]
        np.testing.assert_allclose(np.c_[points[:, 0], points[:, 2]], ref @ f.T, atol=1e-12)
        ok = data["strain_flag"] == sk.FLAG_OK
        assert ok.mean() > 0.9  # edge particles with too few neighbours may be flagged
        e = 0.5 * (f.T @ f - np.eye(2))
        gamma = np.hypot(0.5 * (e[0, 0] - e[1, 1]), e[0, 1])
        np.testing.assert_allclose(data["volumetric_strain"][ok], np.linalg.det(f) - 1.0, atol=1e-10)
        np.testing.assert_allclose(data["max_shear_strain"][ok], gamma, atol=1e-10)
        assert np.isnan(data["volumetric_strain"][~ok]).all()
        assert data["broken_bonds"][:5].tolist() == [k] * 5 and not data["broken_bonds"][5:].any()
        np.testing.assert_allclose(data["velocity"], np.tile([0.25, 0.0, -0.25], (n, 1)))
        assert (data["radius"] >= 0.8).all() and (data["radius"] <= 1.0).all()
        assert not data["material"].any()


def test_strain_options_come_from_strain_file(dem_path, tmp_path):
    """--strain: the neighbour options recorded in strain.nc, not the scene's."""
    out = tmp_path / "vtk"
    strain = tmp_path / "strain.nc"
    import xarray as xr

    ds = xr.Dataset(attrs={"neighbour_factor": 1.2, "min_neighbours": 50, "min_isotropy": 0.05})
    write_dataset(ds, strain, stage="grid")
    args = ["--scene", str(DEFAULT_SCENE), "--input", str(dem_path), "--strain", str(strain), "--out", str(out)]
    assert pv.main(args) == 0
    _, _, data = read_vtu(out / pv.snapshot_name(1))
    assert (data["strain_flag"] == sk.FLAG_TOO_FEW).all()  # nobody has 50 neighbours


def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, scene_dict):
    out = tmp_path / "vtk"
    scene = tmp_path / "scene.yaml"
    scene.write_text(yaml.safe_dump(scene_dict))
    rc = pv.main(["--scene", str(scene), "--input", str(tmp_path / "missing.nc"), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "missing.nc" in err
    assert not out.exists() and not list(tmp_path.glob(".vtk.*"))
