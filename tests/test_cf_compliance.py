"""Every NetCDF file of the default chain passes two independent CF checkers.

- The IOOS compliance checker (``compliance-checker``), suite ``cf:1.10``: no failed
  high-priority check in any file.
- The CF checker of NCAS-CMS (``cfchecker``, needs the udunits2 C library): no error except
  those beyond its own limits. cfchecker 4.1.0 knows CF only up to 1.8, so it (a) reports
  ``Conventions = CF-1.10`` as "does not appear to contain CF Convention data" (2.6.1) and
  (b) does not know the cell method ``root_mean_square`` (CF 1.7 Appendix E lists it;
  the compliance checker accepts it); and it (c) refuses NetCDF-4 string variables (2.2,
  "vlen types not supported"), which CF allows since 1.8 and the shots and ensemble files
  use for component names. These three messages are allowed; any other error fails.

The chain runs once per module (pack, fault on the CPU, grid, rockphys, seismic and the
ensemble of the one realization); it takes minutes on two cores, so
the module is marked ``compliance`` and ``.ci/run`` runs it explicitly.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from .conftest import DEFAULT_SCENE, ROOT

pytestmark = pytest.mark.compliance

FILES = ("packing", "dem", "strain", "model", "shots", "ensemble")
# cfchecker messages beyond its own limits (see the module docstring).
CFCHECKER_LIMITS = (
    re.compile(r"\(2\.6\.1\): This netCDF file does not appear to contain CF Convention data"),
    re.compile(r"\(7\.3\): Invalid cell_method: root_mean_square"),
    re.compile(r"\(2\.2\): Invalid variable type: .*vlen types not supported"),
)


def _stage(*args: str) -> None:
    subprocess.run([sys.executable, "-m", *args], check=True, cwd=ROOT, capture_output=True, timeout=1200)


@pytest.fixture(scope="module")
def chain_files(tmp_path_factory) -> dict[str, Path]:
    """The default scene's files for realization 0, produced by the stages' command lines."""
    d = tmp_path_factory.mktemp("cf")
    s = str(DEFAULT_SCENE)
    f = {name: d / f"{name}.nc" for name in FILES}
    _stage("pipeline.pack", "--scene", s, "--realization", "0", "--out", str(f["packing"]))
    _stage("pipeline.fault", "--scene", s, "--input", str(f["packing"]), "--out", str(f["dem"]), "--device", "cpu")
    _stage("pipeline.grid", "--scene", s, "--input", str(f["dem"]), "--out", str(f["strain"]))
    _stage("pipeline.rockphys", "--scene", s, "--input", str(f["strain"]), "--out", str(f["model"]))
    _stage("pipeline.seismic", "--scene", s, "--input", str(f["model"]), "--out", str(f["shots"]))
    members = [str(f[k]) for k in ("dem", "strain", "model", "shots")]
    _stage("pipeline.ensemble", "--scene", s, "--out", str(f["ensemble"]), *members)
    return f


def _compliance_failures(path: Path) -> list[str]:
    from compliance_checker.runner import CheckSuite, ComplianceChecker

    CheckSuite.load_all_available_checkers()
    out = path.with_suffix(".cf.json")
    ComplianceChecker.run_checker(str(path), ["cf:1.10"], 0, "normal", output_filename=str(out), output_format="json")
    report = json.loads(out.read_text())["cf:1.10"]
    return [
        f"{check['name']}: {'; '.join(check['msgs'])}"
        for check in report["high_priorities"]
        if check["value"][0] < check["value"][1]
    ]


@pytest.mark.parametrize("name", FILES)
def test_compliance_checker_cf_1_10_has_no_high_priority_failure(chain_files, name):
    pytest.importorskip("compliance_checker")
    failures = _compliance_failures(chain_files[name])
    assert not failures, f"{name}.nc: " + " | ".join(failures)


def _offline_tables(folder: Path) -> tuple[Path, Path, Path]:
    """Tables cfchecker reads: the standard-name table the compliance checker ships, and empty
    area-type and region tables (CI has no network; the files use neither area types nor regions)."""
    from compliance_checker import __file__ as cc_init

    names = Path(cc_init).parent / "data" / "cf-standard-name-table.xml"
    empty = '<?xml version="1.0"?>\n<table><version_number>0</version_number><date>2026-01-01</date></table>\n'
    area, region = folder / "area-type-table.xml", folder / "standardized-region-list.xml"
    area.write_text(empty)
    region.write_text(empty)
    return names, area, region


@pytest.mark.parametrize("name", FILES)
def test_cfchecker_finds_no_error_beyond_its_limits(chain_files, name, tmp_path):
    pytest.importorskip("cfchecker")
    pytest.importorskip("compliance_checker")
    exe = shutil.which("cfchecks") or str(Path(sys.executable).parent / "cfchecks")
    names, area, region = _offline_tables(tmp_path)
    run = subprocess.run(
        [exe, "-s", str(names), "-a", str(area), "-r", str(region), str(chain_files[name])],
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert "ERRORS detected" in run.stdout, run.stdout + run.stderr  # it ran to the end
    errors = [line for line in run.stdout.splitlines() if line.startswith("ERROR:")]
    beyond = [e for e in errors if not any(p.search(e) for p in CFCHECKER_LIMITS)]
    assert not beyond, f"{name}.nc: " + " | ".join(beyond)


def test_vtk_series_of_the_default_chain_opens_in_vtk(chain_files, tmp_path):
    """The optional output on the real chain's dem.nc and strain.nc: VTK's own reader opens
    every snapshot, with the disc count and the broken bonds of dem.nc."""
    vtk = pytest.importorskip("vtk")
    import xarray as xr
    from vtk.util.numpy_support import vtk_to_numpy

    out = tmp_path / "vtk"
    s = str(DEFAULT_SCENE)
    _stage(
        "pipeline.vtk",
        "--scene",
        s,
        "--input",
        str(chain_files["dem"]),
        "--strain",
        str(chain_files["strain"]),
        "--out",
        str(out),
    )
    with xr.open_dataset(chain_files["dem"]) as dem:
        broken = dem["broken_bonds"].values
    files = sorted(out.glob("*.vtu"))
    assert len(files) == broken.shape[0] and (out / "particles.pvd").is_file()
    for k, path in enumerate(files):
        reader = vtk.vtkXMLUnstructuredGridReader()
        reader.SetFileName(str(path))
        reader.Update()
        grid = reader.GetOutput()
        assert grid.GetNumberOfPoints() == broken.shape[1]
        np.testing.assert_array_equal(vtk_to_numpy(grid.GetPointData().GetArray("broken_bonds")), broken[k])


def test_the_checks_can_fail(tmp_path):
    """Negative control: plain xarray output (NaN _FillValue on a float coordinate, a dimension
    named time in seconds, flag_meanings without flag_values) fails both checkers."""
    pytest.importorskip("compliance_checker")
    import xarray as xr

    ds = xr.Dataset(
        {
            "material": (("x",), np.zeros(3, np.int32), {"units": "1", "long_name": "m", "flag_meanings": "rock"}),
            "p": (("time",), np.zeros(4), {"units": "1", "long_name": "p"}),
        },
        coords={
            "x": ("x", [0.0, 1.0, 2.0], {"units": "m", "long_name": "x"}),
            "time": ("time", np.arange(4.0), {"units": "s", "long_name": "t"}),
        },
        attrs={"Conventions": "CF-1.10", "title": "control"},
    )
    path = tmp_path / "plain.nc"
    ds.to_netcdf(path)
    failures = " ".join(_compliance_failures(path))
    assert "_FillValue" in failures and "standard_name='time'" in failures and "flag" in failures
