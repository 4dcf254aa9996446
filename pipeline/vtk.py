"""Stage ``vtk``: a realization's DEM snapshots as a VTK time series for ParaView (or OVITO).

    python -m pipeline.vtk --scene S.yaml --input dem.nc [--strain strain.nc] --out DIR

writes, into ``DIR`` (replaced whole once complete, never left half-written):

- ``particles_<i>.vtu``, one VTK XML unstructured grid per saved throw ``i`` (0 = the
  settled reference), each disc a ``vertex`` cell at ``(x, 0, z)``: the model's section lies
  in the x-z plane with z upward (in ParaView look along +y and draw the discs with the
  Point Gaussian representation or a Glyph scaled by ``radius``);
- ``particles.pvd``, the ParaView collection that orders them, ``timestep`` = the throw [m].

Point data (one value per disc): ``radius`` [m], ``material`` (index into the scene's
``materials``, in the order of the scene file), ``layer``, ``displacement`` [m]
(3-vector from the settled reference), ``velocity`` [m/s] (3-vector), ``broken_bonds``
(bonds of the disc broken so far), and the per-particle finite strain of
:mod:`pipeline.strain` against the reference (docs/design.md §4.2): ``volumetric_strain``
(det F - 1), ``max_shear_strain`` (Green-Lagrange, radius of Mohr's circle), both NaN where
``strain_flag`` (0 ok, 1 too few neighbours, 2 collinear, 3 inverted) is not 0. The strain
options (neighbour cut-off, minimum neighbours and isotropy) are those recorded in
``strain.nc`` when ``--strain`` is given, so the particles carry the strains the grid stage
averaged; otherwise the scene's ``grid`` options. The throw of a snapshot is its
``timestep`` in the ``.pvd``; ``dem.nc`` has the time and step of each.

Files are written with meshio (binary, zlib-compressed appended data).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import meshio
import numpy as np
import xarray as xr

from pipeline import strain as sk
from pipeline.config import Scene, load_scene
from pipeline.grid import read_dem
from pipeline.io import InputError, read_dataset

log = logging.getLogger("pipeline.vtk")

#: Name of the collection file in the output folder.
PVD_NAME = "particles.pvd"


def snapshot_name(index: int) -> str:
    """File name of snapshot ``index`` inside the output folder."""
    return f"particles_{index:04d}.vtu"


@dataclass(frozen=True)
class StrainChoice:
    """Per-particle strain options: neighbour cut-off factor, minimum count and isotropy."""

    neighbour_factor: float
    min_neighbours: int
    min_isotropy: float

    @classmethod
    def from_scene(cls, scene: Scene) -> StrainChoice:
        """The options of the scene's ``grid`` section."""
        g = scene.grid
        return cls(float(g.neighbour_factor), int(g.min_neighbours), float(g.min_isotropy))

    @classmethod
    def from_strain_file(cls, path: str | Path) -> StrainChoice:
        """The options recorded in a ``strain.nc`` (its global attributes)."""
        ds = read_dataset(path)
        missing = [k for k in ("neighbour_factor", "min_neighbours", "min_isotropy") if k not in ds.attrs]
        if missing:
            raise InputError(f"{path}: global attribute(s) {', '.join(missing)} missing")
        attrs = ds.attrs
        return cls(float(attrs["neighbour_factor"]), int(attrs["min_neighbours"]), float(attrs["min_isotropy"]))


def _vec3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, 3) vectors ``(a, 0, b)``: x-z section components in 3D."""
    return np.column_stack([a, np.zeros_like(a), b]).astype(np.float64)


def snapshot_meshes(dem: xr.Dataset, scene: Scene, choice: StrainChoice) -> list[meshio.Mesh]:
    """One meshio mesh per saved throw of a ``dem.nc`` dataset.

    Parameters
    ----------
    dem : xarray.Dataset
        Follows the ``dem.nc`` contract (``throw`` starting at 0; ``x``, ``z``,
        ``broken_bonds`` per throw and particle; ``radius``, ``material`` per particle).
    scene : Scene
        Gives the material names.
    choice : StrainChoice
        Per-particle strain options.

    Returns
    -------
    list of meshio.Mesh
        In throw order; points ``(x, 0, z)`` and the point data of the module doc.
    """
    throws = np.asarray(dem["throw"].values, dtype=np.float64)
    if throws.size == 0 or throws[0] != 0.0:
        raise InputError("dem.nc: variable 'throw' must start with the reference throw 0")
    x = np.asarray(dem["x"].values, dtype=np.float64)
    z = np.asarray(dem["z"].values, dtype=np.float64)
    radius = np.asarray(dem["radius"].values, dtype=np.float64)
    n = radius.size
    nb = sk.reference_neighbourhood(
        x[0], z[0], radius, choice.neighbour_factor, choice.min_neighbours, choice.min_isotropy
    )
    zeros = np.zeros_like(x)
    vx = np.asarray(dem["vx"].values, dtype=np.float64) if "vx" in dem else zeros
    vz = np.asarray(dem["vz"].values, dtype=np.float64) if "vz" in dem else zeros
    broken = np.asarray(dem["broken_bonds"].values, dtype=np.int32) if "broken_bonds" in dem else zeros.astype(np.int32)
    layer = np.asarray(dem["layer"].values, dtype=np.int32) if "layer" in dem else np.zeros(n, np.int32)
    material = np.asarray(dem["material"].values, dtype=np.int32)
    cells = [meshio.CellBlock("vertex", np.arange(n, dtype=np.int64)[:, None])]
    meshes = []
    for t in range(throws.size):
        eps_v, gamma, flag = sk.particle_strain(nb, x[0], z[0], x[t], z[t])
        point_data = {
            "radius": radius,
            "material": material,
            "layer": layer,
            "displacement": _vec3(x[t] - x[0], z[t] - z[0]),
            "velocity": _vec3(vx[t], vz[t]),
            "broken_bonds": broken[t],
            "volumetric_strain": eps_v,
            "max_shear_strain": gamma,
            "strain_flag": flag.astype(np.int8),
        }
        meshes.append(meshio.Mesh(_vec3(x[t], z[t]), cells, point_data=point_data))
    return meshes


def write_pvd(path: str | Path, throws: Sequence[float], files: Sequence[str]) -> Path:
    """Write the ParaView collection of ``files`` with ``timestep`` = throw [m]."""
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    collection = ET.SubElement(root, "Collection")
    for throw, name in zip(throws, files, strict=True):
        ET.SubElement(collection, "DataSet", timestep=repr(float(throw)), group="", part="0", file=name)
    ET.indent(root)
    ET.ElementTree(root).write(path, xml_declaration=True, encoding="utf-8")
    return Path(path)


def write_series(dem: xr.Dataset, scene: Scene, choice: StrainChoice, folder: str | Path) -> Path:
    """Write the time series into ``folder`` atomically (a sibling temporary folder, renamed).

    Returns
    -------
    Path
        The ``.pvd`` collection file.
    """
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".part", dir=folder.parent))
    try:
        meshes = snapshot_meshes(dem, scene, choice)
        names = [snapshot_name(i) for i in range(len(meshes))]
        for mesh, name in zip(meshes, names, strict=True):
            meshio.write(tmp / name, mesh, file_format="vtu", binary=True, compression="zlib")
        write_pvd(tmp / PVD_NAME, dem["throw"].values, names)
        os.chmod(tmp, 0o777 & ~_umask())
        if folder.exists():
            shutil.rmtree(folder)
        os.replace(tmp, folder)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            shutil.rmtree(tmp)
        raise
    log.info("%d snapshots of %d particles -> %s", len(names), dem.sizes["particle"], folder / PVD_NAME)
    return folder / PVD_NAME


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def run(args: argparse.Namespace) -> Path:
    """Do the stage for parsed command-line arguments (``scene``, ``input``, ``strain``, ``out``)."""
    scene = load_scene(args.scene)
    dem = read_dem(args.input)
    for name in ("broken_bonds", "vx", "vz"):
        if name not in dem:
            raise InputError(f"{args.input}: required variable '{name}' is missing")
    choice = StrainChoice.from_strain_file(args.strain) if args.strain else StrainChoice.from_scene(scene)
    return write_series(dem, scene, choice, args.out)


def build_parser() -> argparse.ArgumentParser:
    """Command-line parser of the stage."""
    parser = argparse.ArgumentParser(
        prog="pipeline.vtk", description="DEM snapshots of dem.nc as a VTK time series (.vtu + .pvd)."
    )
    parser.add_argument("--scene", required=True, help="scene YAML file")
    parser.add_argument("--input", required=True, help="dem.nc from the fault stage")
    parser.add_argument("--strain", default=None, help="strain.nc whose strain options to use (default: the scene's)")
    parser.add_argument("--out", required=True, help="output folder (replaced)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: ``python -m pipeline.vtk --scene S.yaml --input dem.nc --out DIR``.

    Returns
    -------
    int
        0 on success, 2 on bad input (one line on stderr, nothing written).
    """
    from pipeline.cli import stage_entry

    return stage_entry(run, build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
