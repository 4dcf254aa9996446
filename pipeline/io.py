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
import errno
import hashlib
import json
import math
import os
import platform
import sys
import tempfile
from collections.abc import Callable, Iterable, Mapping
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


class OutputError(RuntimeError):
    """An output that could not be written (disk full, file-size limit, read-only, a folder ...).

    The message is one line naming the file and the reason; nothing half-written is left.
    """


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
        Whether NaN values are acceptable. Infinities never are.
    allow_all_nan : bool
        Whether a variable may be NaN everywhere (with ``allow_nan``); by default a field
        without a single value is refused.
    """

    units: str | None = None
    dims: tuple[str, ...] | None = None
    allow_nan: bool = False
    allow_all_nan: bool = False


@dataclass(frozen=True)
class BlockVariable:
    """A float64 data variable written into the file block by block along its first dimension.

    For an output too large to hold in memory (the ensemble's ``N x N`` gather correlations):
    :func:`write_dataset` creates it in the file and fills it from ``blocks``, one block in
    memory at a time. The variable has no ``_FillValue``: NaN is stored as NaN.

    Parameters
    ----------
    dims : tuple of str
        Dimensions, each one of the dataset's.
    attrs : mapping
        Attributes; ``units`` and ``long_name`` are required as for every variable.
    blocks : callable
        ``blocks()`` yields ``(start, values)``: ``values`` of shape ``(rows, *rest)`` is the
        variable at ``start:start + rows`` of its first dimension. Together the blocks must
        cover the first dimension exactly once.
    """

    dims: tuple[str, ...]
    attrs: Mapping[str, object]
    blocks: Callable[[], Iterable[tuple[int, np.ndarray]]]

    def to_array(self, sizes: Mapping[str, int]) -> np.ndarray:
        """The whole variable in memory (for small outputs and tests), from the blocks."""
        out = np.full(tuple(sizes[d] for d in self.dims), np.nan)
        for start, values in self.blocks():
            out[start : start + len(values)] = values
        return out


#: Bytes of one HDF5 chunk of a :class:`BlockVariable` (whole rows of its first dimension).
BLOCK_CHUNK_BYTES = 2**20


def _write_block_variables(path: str, sizes: Mapping[str, int], variables: Mapping[str, BlockVariable]) -> None:
    """Create ``variables`` in the NetCDF-4 file ``path`` and fill each from its blocks."""
    import netCDF4

    with netCDF4.Dataset(path, "a") as nc:
        for name, var in variables.items():
            shape = tuple(sizes[d] for d in var.dims)
            row_bytes = 8 * math.prod(shape[1:])
            rows_per_chunk = min(max(shape[0], 1), max(1, BLOCK_CHUNK_BYTES // max(row_bytes, 1)))
            out = nc.createVariable(
                name,
                "f8",
                var.dims,
                zlib=True,
                complevel=4,
                fill_value=False,
                chunksizes=(rows_per_chunk, *shape[1:]) if all(shape) else None,
            )
            # HDF5 keeps written chunks in a per-variable cache (by default far larger than a
            # chunk): two chunks are enough for blocks of whole rows, and keep memory flat in N
            out.set_var_chunk_cache(size=2 * rows_per_chunk * row_bytes, nelems=7, preemption=1.0)
            out.setncatts({k: v for k, v in var.attrs.items() if k != "_FillValue"})
            written = np.zeros(shape[0], bool)
            for start, values in var.blocks():
                values = np.asarray(values, np.float64)
                stop = start + values.shape[0]
                if values.shape[1:] != shape[1:] or start < 0 or stop > shape[0] or written[start:stop].any():
                    raise ValueError(
                        f"variable '{name}': block of shape {values.shape} at {start} does not fit {shape} "
                        "or overlaps another block"
                    )
                out[start:stop] = values
                written[start:stop] = True
            if not written.all():
                raise ValueError(f"variable '{name}': {int((~written).sum())} of {shape[0]} rows not written")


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
    """Global attributes that say where a file came from (docs/design.md §3).

    ``inputs`` lists ``<name> sha256:<digest>`` per file read; for NetCDF files the digest is
    :func:`data_sha256` (over the data and the non-volatile attributes, not the bytes), so
    identical runs record identical digests.
    """
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    inputs = [Path(p) for p in inputs]
    attrs: dict[str, str | int] = {
        "Conventions": CONVENTIONS,
        "stage": stage,
        "pipeline_version": __version__,
        "history": f"{now} {stage}: " + " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "inputs": "; ".join(f"{p.name} sha256:{data_sha256(p)}" for p in inputs) or "none",
        "python_version": platform.python_version(),
        "xarray_version": xr.__version__,
        "numpy_version": np.__version__,
        "created": now,
    }
    if scene is not None:
        attrs["scene"] = scene.to_yaml()
        attrs["scene_name"] = scene.name
        attrs["scene_sha256"] = scene.sha256
        if "calibration" in scene.raw:  # rock properties and the micro-parameters derived from them
            import json

            attrs["calibration"] = json.dumps(scene.raw["calibration"], sort_keys=True)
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
    scene_sections: Iterable[str] | None = None,
    blocks: Mapping[str, BlockVariable] | None = None,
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
    scene_sections : iterable of str, optional
        Scene sections (dotted key paths) the file depends on; their digests are recorded
        in ``scene_sections_sha256`` (see :func:`record_scene_sections`). Default:
        :func:`sections_for_stage`.
    blocks : mapping of str to BlockVariable, optional
        Variables written after the others, one block at a time (:class:`BlockVariable`).

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ValueError
        A variable lacks ``units`` or ``long_name``, or a block variable's dimension is not
        the dataset's or its blocks do not cover it; nothing is written.
    OutputError
        The file could not be written (one line naming it and the reason); no temporary
        file is left.
    """
    path = Path(path)
    _check_attributes(ds)
    blocks = dict(blocks or {})
    for name, var in blocks.items():
        missing = [a for a in ("units", "long_name") if a not in var.attrs]
        if missing:
            raise ValueError(f"variable '{name}' lacks attribute(s) {', '.join(missing)}")
        unknown = [d for d in var.dims if d not in ds.sizes]
        if unknown or name in ds.variables:
            raise ValueError(f"block variable '{name}': dimension(s) {unknown} not in the dataset, or name taken")
    inputs = list(inputs)
    out = ds.copy()
    for var in out.variables.values():
        var.attrs = dict(var.attrs)  # cf_attributes must not change the caller's attributes
    out.attrs = {"title": _title(stage, scene, realization), **ds.attrs}
    out.attrs.update(provenance(stage, scene, realization, seed, inputs))
    if scene is not None:
        out.attrs[SECTIONS_ATTRIBUTE] = record_scene_sections(scene, stage, inputs, scene_sections)
    cf_attributes(out)
    encoding = cf_encoding(out, encoding)
    with output_errors(path):
        tmp = _temporary_beside(path, ".part")
        try:
            out.to_netcdf(tmp, engine="netcdf4", format="NETCDF4", encoding=dict(encoding))
            if blocks:
                _write_block_variables(tmp, dict(out.sizes), blocks)
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
            publish(tmp, path)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise
    return path


def read_dataset(
    path: str | Path,
    required: Mapping[str, VarSpec] | None = None,
    scene: Scene | None = None,
    drop_variables: Iterable[str] = (),
) -> xr.Dataset:
    """Open a NetCDF file, load it into memory and check its variables.

    Parameters
    ----------
    path : str or Path
        The file.
    required : mapping of name to VarSpec
        Variables (data or coordinate) that must exist with these units/dims/NaN policy;
        their values must be finite (NaN only where the spec allows it).
    scene : Scene, optional
        The scene the stage runs; the file must come from the same values of the scene
        sections it depends on (:func:`check_scene_sections`).
    drop_variables : iterable of str
        Variables not read (a large one the reader takes a part of by itself).

    Returns
    -------
    xarray.Dataset
        Loaded in memory; the file is closed.

    Raises
    ------
    InputError
        Naming the file and the variable: missing file or variable, wrong units or
        dimensions, NaN where none may be, an infinity; or the section of the scene that
        differs.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        with xr.open_dataset(
            path, engine="netcdf4", decode_times=False, drop_variables=list(drop_variables) or None
        ) as handle:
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
        check_values(path, name, var.values, spec)
    if scene is not None:
        check_scene_sections(path, ds, scene)
    return ds


def scene_from_file(ds: xr.Dataset, source: str = "<file>") -> Scene:
    """Rebuild the scene recorded in a file's ``scene`` attribute."""
    import yaml

    from pipeline.config import SceneLoader, scene_from_dict

    if "scene" not in ds.attrs:
        raise InputError(f"{source}: global attribute 'scene' is missing")
    return scene_from_dict(yaml.load(ds.attrs["scene"], Loader=SceneLoader), source=source)  # noqa: S506


# ------------------------------------------------------------------ write failures
def _temporary_beside(path: Path, suffix: str) -> str:
    """A new empty hidden file ``.<name>.XXXX<suffix>`` in the target's folder (created if needed)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    return tmp


_WRITE_REASONS = {
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EFBIG: "file too large (file-size limit)",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.EISDIR: "is a folder",
    errno.ENOTDIR: "a parent is not a folder",
    errno.ENOENT: "no such folder",
}


def describe_os_error(exc: BaseException) -> str:
    """A short reason for an OSError (or a NetCDF library error) writing a file."""
    if isinstance(exc, OSError) and exc.errno in _WRITE_REASONS:
        return _WRITE_REASONS[exc.errno]
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror.lower()
    text = " ".join(str(exc).split())
    return text[:200] if text else type(exc).__name__


def check_output_path(path: str | Path) -> Path:
    """Refuse an output path that cannot be a file, before any work is done.

    Raises
    ------
    OutputError
        ``path`` is an existing folder, or its folder exists but cannot be written.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder; give a file name for the output")
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"{path}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{path}: folder {parent} is not writable")
    return path


@contextlib.contextmanager
def output_errors(path: str | Path):
    """Turn an OSError (or a NetCDF library error) while writing ``path`` into :class:`OutputError`."""
    try:
        yield
    except OutputError:
        raise
    except (OSError, RuntimeError) as exc:
        if isinstance(exc, RuntimeError) and not _is_netcdf_error(exc):
            raise
        raise OutputError(f"{path}: cannot write: {describe_os_error(exc)}") from None


def _is_netcdf_error(exc: RuntimeError) -> bool:
    return "NetCDF" in str(exc) or "HDF" in str(exc) or type(exc).__module__.startswith("netCDF4")


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename (nothing partial left).

    Raises
    ------
    OutputError
        The file could not be written; the temporary file is removed.
    """
    path = Path(path)
    with output_errors(path):
        tmp = _temporary_beside(path, ".part")
        try:
            with open(tmp, "w", encoding="utf-8") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            publish(tmp, path)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise
    return path


# ------------------------------------------------------------------ values
def check_values(path: str | Path, name: str, values: np.ndarray, spec: VarSpec) -> None:
    """Refuse infinities always, NaN unless ``spec.allow_nan``, all-NaN unless ``spec.allow_all_nan``.

    Raises
    ------
    InputError
        Naming the file, the variable and the count of bad values.
    """
    values = np.asarray(values)
    if values.dtype.kind not in "fc":
        return
    inf = np.isinf(values)
    if inf.any():
        raise InputError(f"{path}: variable '{name}' holds {int(inf.sum())} infinite value(s), none allowed")
    nan = np.isnan(values)
    if not spec.allow_nan and nan.any():
        raise InputError(f"{path}: variable '{name}' holds {int(nan.sum())} NaN value(s), none allowed")
    if values.size and not spec.allow_all_nan and nan.all():
        raise InputError(f"{path}: variable '{name}' is NaN everywhere ({values.size} values)")


# ------------------------------------------------------------------ scene sections
#: Global attribute holding ``{section: sha256}`` of the scene sections a file depends on.
SECTIONS_ATTRIBUTE = "scene_sections_sha256"
#: Scene keys no stage's result depends on (documentation only).
SECTIONS_NOT_DEPENDED_ON = ("description",)


def _canonical(value: object) -> object:
    """Scene values in a form whose JSON is canonical: 240.0 and 240 are the same number."""
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_canonical(v) for v in value]
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return int(value)
    return value


def section_sha256(scene: Scene, section: str) -> str:
    """SHA-256 of the canonical JSON of one scene section (a dotted key path, e.g. ``acquisition.shots``).

    A section the scene lacks hashes as JSON ``null``.
    """
    from pipeline.stages import depended_value

    # dotted path; "*" components and "*" (the whole scene) allowed; job-grouping keys left out
    node = depended_value(scene.raw, section)
    text = json.dumps(_canonical(node), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def sections_for_stage(stage: str, scene: Scene) -> tuple[str, ...]:
    """The scene key paths a file written by ``stage`` depends on itself.

    The stage registry (:func:`pipeline.stages.sections_read`) owns the lists; the sections
    of the upstream stages come from the input files (:func:`record_scene_sections`). A
    writer outside the registry gets every top-level section but
    :data:`SECTIONS_NOT_DEPENDED_ON`, which is safe: its file is refused after any change of
    the scene that could matter.
    """
    from pipeline import stages

    if stage in stages.BY_NAME:
        return stages.sections_read(stage, cumulative=False, scene=scene)
    return tuple(k for k in scene.raw if k not in SECTIONS_NOT_DEPENDED_ON)


def recorded_sections(ds_or_attrs: xr.Dataset | Mapping[str, object], source: str | Path = "<file>") -> dict[str, str]:
    """The ``{section: sha256}`` a file records (empty if it records none).

    Raises
    ------
    InputError
        The attribute is not a JSON object of strings.
    """
    attrs = ds_or_attrs.attrs if isinstance(ds_or_attrs, xr.Dataset) else ds_or_attrs
    text = attrs.get(SECTIONS_ATTRIBUTE)
    if text is None:
        return {}
    try:
        data = json.loads(str(text))
    except ValueError:
        data = None
    if not isinstance(data, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
        raise InputError(f"{source}: global attribute '{SECTIONS_ATTRIBUTE}' is not a JSON object of digests")
    return data


def record_scene_sections(
    scene: Scene, stage: str, inputs: Iterable[str | Path] = (), sections: Iterable[str] | None = None
) -> str:
    """The JSON ``{section: sha256}`` a file of ``stage`` records.

    The sections are those given (default :func:`sections_for_stage`) and those the input
    files record (what the upstream stages depended on), so that a reader can check the
    whole chain with the file alone.
    """
    keys = set(sections_for_stage(stage, scene) if sections is None else sections)
    for p in inputs:
        p = Path(p)
        if p.suffix == ".nc" and p.is_file():
            with contextlib.suppress(OSError, ValueError, InputError):
                keys |= set(recorded_sections(global_attributes(p), p))
    return json.dumps({k: section_sha256(scene, k) for k in sorted(keys)}, sort_keys=True)


def check_scene_sections(path: str | Path, ds: xr.Dataset, scene: Scene) -> None:
    """Refuse a file made with other values of the scene sections it records.

    A file without the attribute (written without a scene) is not checked.

    Raises
    ------
    InputError
        Naming the file and the first section that differs.
    """
    realization, seed = ds.attrs.get("realization"), ds.attrs.get("seed")
    if realization is not None and seed is not None:  # a per-realization file: its seed is part of the scene
        seeds = scene.realizations.seeds
        expected = int(seeds[int(realization)]) if 0 <= int(realization) < len(seeds) else None
        if expected != int(seed):
            raise InputError(
                f"{path}: made for realization {int(realization)} with seed {int(seed)}; the 'realizations' "
                f"section of --scene gives {'no such realization' if expected is None else f'seed {expected}'}; "
                "rerun the stage that wrote it"
            )
    for section, digest in sorted(recorded_sections(ds, path).items()):
        if section_sha256(scene, section) != digest:
            made = ds.attrs.get("scene_name", "?")
            raise InputError(
                f"{path}: made with another '{section}' section of the scene (file from scene '{made}', "
                f"--scene is '{scene.name}'); rerun the stage that wrote it"
            )


# ------------------------------------------------------------------ data digest
#: Global attributes that change between identical runs (times, wall clocks, how the seismic
#: stage got its Operator and how many realizations a seismic or faulting job ran): not hashed.
VOLATILE_ATTRIBUTES = ("history", "created", "operator_source", "seismic_batch_size", "fault_batch_size")


def is_volatile_attribute(name: str) -> bool:
    """Whether a global attribute records when or how fast, not what (see :data:`VOLATILE_ATTRIBUTES`)."""
    return (
        name in VOLATILE_ATTRIBUTES
        or "wall_time" in name
        or name.endswith("_seconds")
        or name.endswith("_per_second")
        or name == "wall_seconds"
    )


def _attr_text(value: object) -> str:
    if isinstance(value, np.ndarray):
        return repr(value.tolist())
    if isinstance(value, np.generic):
        return repr(value.item())
    return repr(value)


def data_sha256(path: str | Path) -> str:
    """SHA-256 over a NetCDF file's data, not its bytes: identical runs give identical digests.

    Hashed: every variable (name, dimensions, dtype, shape, attributes, raw values) and the
    global attributes except the volatile ones (:func:`is_volatile_attribute`: creation
    time, history, wall-clock timings). Other files hash their bytes (:func:`sha256_of`).
    The file is read with netCDF4 itself, raw (no masking, scaling or character decoding:
    what xarray reads with ``decode_cf=False``), because the ensemble stage hashes every
    file of every realization and xarray's dataset construction cost 20-40 ms a file.
    """
    import netCDF4

    path = Path(path)
    if path.suffix != ".nc":
        return sha256_of(path)
    digest = hashlib.sha256()
    with netCDF4.Dataset(path, "r") as nc:
        for name in sorted(map(str, nc.variables)):
            var = nc.variables[name]
            var.set_auto_maskandscale(False)
            var.set_auto_chartostring(False)
            values = np.ascontiguousarray(var[...])
            if values.dtype.kind == "O" and all(isinstance(v, str) for v in values.flat):
                values = np.asarray(values.tolist(), dtype=str)  # variable-length strings, as xarray reads them
            digest.update(f"{name}|{tuple(var.dimensions)}|{values.dtype.str}|{values.shape}|".encode())
            digest.update(repr(sorted((k, _attr_text(var.getncattr(k))) for k in var.ncattrs())).encode())
            if values.dtype.kind == "O":
                digest.update(repr(values.tolist()).encode())
            else:
                digest.update(values.tobytes())
        stable = sorted((k, _attr_text(nc.getncattr(k))) for k in nc.ncattrs() if not is_volatile_attribute(k))
        digest.update(repr(stable).encode())
    return digest.hexdigest()


def global_attributes(path: str | Path) -> dict[str, object]:
    """A NetCDF file's global attributes alone (netCDF4, no variable read)."""
    import netCDF4

    with netCDF4.Dataset(path, "r") as nc:
        return {k: nc.getncattr(k) for k in nc.ncattrs()}


# ------------------------------------------------------------------ products
def read_product(
    path: str | Path,
    stage: str | None = None,
    required: Mapping[str, VarSpec] | None = None,
    scene: Scene | None = None,
) -> xr.Dataset:
    """Read a pipeline product strictly: for readers (the report) that take whole files.

    Beyond :func:`read_dataset`: the file's ``stage`` attribute must be ``stage``; every data
    variable must carry ``units``; no floating-point variable may hold an infinity or be
    NaN everywhere.

    Raises
    ------
    InputError
        Naming the file and the variable or attribute.
    """
    ds = read_dataset(path, required, scene)
    if stage is not None and ds.attrs.get("stage") != stage:
        raise InputError(f"{path}: written by stage {ds.attrs.get('stage')!r}, expected a {stage} file")
    for name, var in ds.data_vars.items():
        if "units" not in var.attrs:
            raise InputError(f"{path}: variable '{name}' has no 'units' attribute")
        check_values(path, str(name), var.values, VarSpec(allow_nan=True))
    return ds


# ------------------------------------------------------------------ discs against the scene
def check_discs(
    path: str | Path, radius: np.ndarray, scene: Scene, x: np.ndarray | None = None, z: np.ndarray | None = None
) -> None:
    """Refuse disc radii outside the scene's ``particles`` range and, given ``x``/``z``, centres
    outside the domain (a packing: before any displacement).

    Raises
    ------
    InputError
        Naming the file, the variable, how many discs and the first bad value.
    """
    radius = np.asarray(radius, dtype=float)
    lo, hi = scene.particles.radius_min, scene.particles.radius_max
    tol = 1e-9 * hi
    bad = (radius < lo - tol) | (radius > hi + tol)
    if bad.any():
        raise InputError(
            f"{path}: variable 'radius' holds {int(bad.sum())} radius(es) outside the scene's "
            f"particles range [{lo:g}, {hi:g}] m (first: {radius[np.argmax(bad)]:g} m)"
        )
    width, height = scene.domain.width, scene.domain.height
    for name, values, top in (("x", x, width), ("z", z, height)):
        if values is None:
            continue
        values = np.asarray(values, dtype=float)
        bad = (values < -tol) | (values > top + tol)
        if bad.any():
            raise InputError(
                f"{path}: variable '{name}' holds {int(bad.sum())} disc centre(s) outside the domain "
                f"[0, {top:g}] m (first: {values[np.argmax(bad)]:g} m)"
            )
