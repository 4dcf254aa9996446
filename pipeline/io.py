"""NetCDF input and output for every stage: CF attributes, provenance, atomic writes.

Every file the pipeline writes goes through :func:`write_dataset`, which refuses a variable
without ``units`` and ``long_name``, adds the CF and provenance global attributes of
docs/design.md §3, and writes to a temporary file beside the target that is renamed into place
only once complete (so a failure or Ctrl-C never leaves a partial file). Every file a stage
reads goes through :func:`read_dataset`, which names the file and variable in its errors.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import os
import platform
import sys
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import xarray as xr

from pipeline import __version__

if TYPE_CHECKING:
    from pipeline.config import Scene

CONVENTIONS = "CF-1.10"
# CF (section 4.4) identifies a time coordinate by units "<unit> since <reference>". The seismic
# time axes (dimension ``time``) count seconds from the source start, which has no calendar
# date: files carry this nominal reference, and :func:`read_dataset` turns it back into "s".
RELATIVE_TIME_UNITS = "seconds since 1970-01-01 00:00:00"
# What each stage's file holds, for the CF ``title`` where the stage sets none.
STAGE_TITLES = {
    "pack": "disc packing",
    "fault": "DEM snapshots of disc positions, velocities and broken bonds",
    "grid": "strain fields gridded from the DEM snapshots",
    "rockphys": "P-wave, S-wave velocity and density models",
    "seismic": "synthetic shot gathers",
    "ensemble": "ensemble statistics",
    "study": "speed-against-accuracy study",
}


class InputError(ValueError):
    """An input file that cannot be used; the message names the file and variable."""


@dataclass(frozen=True)
class VarSpec:
    """What a reader requires of one variable.

    Parameters
    ----------
    units : str or None
        Required ``units`` attribute (None: not checked).
    dims : tuple of str or None
        Required dimension names in order (None: not checked).
    allow_nan : bool
        Whether NaN values are acceptable.
    """

    units: str | None = None
    dims: tuple[str, ...] | None = None
    allow_nan: bool = False


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def publish(tmp: str | Path, path: str | Path) -> None:
    """Move a finished temporary file into place with the usual permissions.

    ``mkstemp`` creates files readable by their owner only; the published file gets
    ``0666 & ~umask`` like any file the user creates.
    """
    os.chmod(tmp, 0o666 & ~_umask())
    os.replace(tmp, path)


def sha256_of(path: str | Path, chunk: int = 1 << 20) -> str:
    """SHA-256 hex digest of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def _check_attributes(ds: xr.Dataset) -> None:
    for name, var in list(ds.data_vars.items()) + list(ds.coords.items()):
        missing = [a for a in ("units", "long_name") if a not in var.attrs]
        if missing:
            raise ValueError(f"variable '{name}' lacks attribute(s) {', '.join(missing)}")


def provenance(
    stage: str,
    scene: Scene | None = None,
    realization: int | None = None,
    seed: int | None = None,
    inputs: Iterable[str | Path] = (),
) -> dict[str, str | int]:
    """Global attributes that say where a file came from (docs/design.md §3)."""
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    inputs = [Path(p) for p in inputs]
    attrs: dict[str, str | int] = {
        "Conventions": CONVENTIONS,
        "stage": stage,
        "pipeline_version": __version__,
        "history": f"{now} {stage}: " + " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "inputs": "; ".join(f"{p.name} sha256:{sha256_of(p)}" for p in inputs) or "none",
        "python_version": platform.python_version(),
        "xarray_version": xr.__version__,
        "numpy_version": np.__version__,
        "created": now,
    }
    if scene is not None:
        attrs["scene"] = scene.to_yaml()
        attrs["scene_name"] = scene.name
        attrs["scene_sha256"] = scene.sha256
    if realization is not None:
        attrs["realization"] = int(realization)
        if seed is None and scene is not None:
            seed = scene.seed_of(realization)
    if seed is not None:
        attrs["seed"] = int(seed)
    return attrs


OUTSIDE_ROCK = -1  # material index of a grid cell without rock


def material_flags(names: Iterable[str], outside_rock: bool = False) -> dict[str, object]:
    """CF flag attributes of a material-index variable.

    Parameters
    ----------
    names : iterable of str
        Material names in index order (0, 1, ...).
    outside_rock : bool
        Whether the variable also holds :data:`OUTSIDE_ROCK` (-1) for cells without rock; it is
        then declared as the flag ``outside_rock`` (a meaning, not missing data).

    Returns
    -------
    dict
        ``flag_values`` (int32) and ``flag_meanings``.
    """
    names = list(names)
    values = np.arange(len(names), dtype=np.int32)
    if outside_rock:
        values = np.concatenate([np.array([OUTSIDE_ROCK], dtype=np.int32), values])
        names = ["outside_rock", *names]
    return {"flag_values": values, "flag_meanings": " ".join(names)}


def _title(stage: str, scene: Scene | None, realization: int | None) -> str:
    what = STAGE_TITLES.get(stage, f"{stage} stage output")
    if scene is not None:
        what += f" of scene {scene.name}"
    if realization is not None:
        what += f", realization {int(realization)}"
    return what


def cf_encoding(ds: xr.Dataset, encoding: Mapping[str, Mapping] | None = None) -> dict[str, dict]:
    """NetCDF encoding of ``ds`` that keeps the file CF-clean.

    Floats are compressed (zlib level 4) where ``encoding`` says nothing of a variable;
    coordinates never get a ``_FillValue`` (CF 2.5.1 forbids one on coordinate variables, and
    xarray would write NaN on every float), nor do float data variables without NaN.

    Parameters
    ----------
    ds : xarray.Dataset
        The dataset to write.
    encoding : mapping, optional
        Per-variable encodings from the caller; they win over the defaults here.

    Returns
    -------
    dict
        Encoding for :meth:`xarray.Dataset.to_netcdf`.
    """
    out: dict[str, dict] = {}
    for name, var in ds.variables.items():
        enc: dict = {}
        if name in ds.data_vars and var.dtype.kind in "fiu" and var.ndim > 0:
            enc.update(zlib=True, complevel=4)
        if var.dtype.kind == "f" and (name in ds.coords or not np.isnan(var.values).any()):
            enc["_FillValue"] = None
        enc.update((encoding or {}).get(name, {}))
        if enc:
            out[str(name)] = enc
    return out


def cf_attributes(ds: xr.Dataset) -> xr.Dataset:
    """Attributes and coordinates a CF checker expects that the stages need not spell out.

    A dimension without a coordinate variable gets its 0-based index as one (int32). A
    dimension coordinate ``time`` in seconds becomes a CF time coordinate (``standard_name``
    time, ``axis`` T, units :data:`RELATIVE_TIME_UNITS`, the reference explained in a comment).

    Parameters
    ----------
    ds : xarray.Dataset
        Modified in place.

    Returns
    -------
    xarray.Dataset
        ``ds``.
    """
    for dim, size in list(ds.sizes.items()):
        if dim not in ds.variables:  # an index dimension: give it its index as coordinate
            ds.coords[dim] = (dim, np.arange(size, dtype=np.int32), {"units": "1", "long_name": f"{dim} index"})
    time = ds.variables.get("time")
    if time is not None and time.dims == ("time",) and time.attrs.get("units") == "s":
        attrs = time.attrs
        note = "the reference date in units is nominal: time counts from the source start"
        attrs.update(units=RELATIVE_TIME_UNITS, standard_name="time", axis="T")
        attrs["comment"] = f"{attrs['comment']}; {note}" if attrs.get("comment") else note
    return ds


def write_dataset(
    ds: xr.Dataset,
    path: str | Path,
    *,
    stage: str,
    scene: Scene | None = None,
    realization: int | None = None,
    seed: int | None = None,
    inputs: Iterable[str | Path] = (),
    encoding: Mapping[str, Mapping] | None = None,
) -> Path:
    """Write ``ds`` to ``path`` atomically, with CF and provenance attributes.

    Parameters
    ----------
    ds : xarray.Dataset
        Every data variable and coordinate must carry ``units`` and ``long_name``.
    path : str or Path
        Target file; its folder is created if needed.
    stage : str
        Name of the writing stage (``pack``, ``fault`` ...).
    scene, realization, seed, inputs
        Provenance: the resolved scene, realization index, seed, and the files read.
    encoding : mapping, optional
        Per-variable encodings passed to :meth:`xarray.Dataset.to_netcdf`, over the defaults
        of :func:`cf_encoding`.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ValueError
        A variable lacks ``units`` or ``long_name``; nothing is written.
    """
    path = Path(path)
    _check_attributes(ds)
    out = ds.copy()
    for var in out.variables.values():
        var.attrs = dict(var.attrs)  # cf_attributes must not change the caller's attributes
    out.attrs = {"title": _title(stage, scene, realization), **ds.attrs}
    out.attrs.update(provenance(stage, scene, realization, seed, inputs))
    cf_attributes(out)
    encoding = cf_encoding(out, encoding)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    try:
        out.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=dict(encoding))
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        publish(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def read_dataset(path: str | Path, required: Mapping[str, VarSpec] | None = None) -> xr.Dataset:
    """Open a NetCDF file, load it into memory and check its variables.

    Parameters
    ----------
    path : str or Path
        The file.
    required : mapping of name to VarSpec
        Variables (data or coordinate) that must exist with these units/dims/NaN policy.

    Returns
    -------
    xarray.Dataset
        Loaded in memory; the file is closed.

    Raises
    ------
    InputError
        Naming the file and the variable: missing file or variable, wrong units or
        dimensions, NaN where none may be.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        with xr.open_dataset(path, engine="netcdf4", decode_times=False) as handle:
            ds = handle.load()
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable NetCDF file ({exc})") from None
    for var in ds.variables.values():
        if var.attrs.get("units") == RELATIVE_TIME_UNITS:
            var.attrs["units"] = "s"
    for name, spec in (required or {}).items():
        if name not in ds.variables:
            raise InputError(f"{path}: required variable '{name}' is missing")
        var = ds[name]
        if spec.units is not None and var.attrs.get("units") != spec.units:
            raise InputError(f"{path}: variable '{name}' has units '{var.attrs.get('units')}', expected '{spec.units}'")
        if spec.dims is not None and tuple(var.dims) != tuple(spec.dims):
            raise InputError(f"{path}: variable '{name}' has dimensions {tuple(var.dims)}, expected {tuple(spec.dims)}")
        if not spec.allow_nan and var.dtype.kind == "f" and np.isnan(var.values).any():
            count = int(np.isnan(var.values).sum())
            raise InputError(f"{path}: variable '{name}' holds {count} NaN value(s), none allowed")
    return ds


def scene_from_file(ds: xr.Dataset, source: str = "<file>") -> Scene:
    """Rebuild the scene recorded in a file's ``scene`` attribute."""
    import yaml

    from pipeline.config import SceneLoader, scene_from_dict

    if "scene" not in ds.attrs:
        raise InputError(f"{source}: global attribute 'scene' is missing")
    return scene_from_dict(yaml.load(ds.attrs["scene"], Loader=SceneLoader), source=source)  # noqa: S506
