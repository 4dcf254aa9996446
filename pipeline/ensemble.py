"""Stage ``ensemble``: statistics over the realizations of a scene, fault metrics, trace statistics.

``python -m pipeline.ensemble --scene S.yaml --out ensemble.nc FILES...``

FILES are the per-realization products: ``strain.nc`` (required for every realization),
``model.nc`` and, optionally, ``shots.nc`` and ``dem.nc``. Each file is identified by its
global attributes, not its name: ``stage`` gives the kind (grid -> strain, rockphys -> model,
seismic -> shots, fault -> dem) and ``realization`` the realization. A kind given for one
realization must be given for all, at most once each; each file must agree with the scene on
the key paths its writer read (:func:`pipeline.stages.sections_read`), and all share the grid,
throws and acquisition. packing.nc files
(stage ``pack``) are skipped, so that ``r*/*.nc`` can be passed as it is.

The realizations are read one at a time (``--memory-budget MIB``, ``--scratch DIR``), so that
memory does not grow with their number ``N`` except for the per-realization metrics below
(``O(N)`` scalars, a few kB per realization): per-cell means and variances are Welford
moments (:mod:`pipeline.streaming`; equal to numpy's two-pass ``nanmean`` / ``nanstd`` to
1e-12 relative), the fields and unit gathers of every realization are spilled to an unnamed
temporary file in ``DIR`` (``N`` x 8 bytes x (5 x cells + traces samples)), replayed in
realization order for the SEM decay, and read back a chunk of columns of at most ``MIB`` at a
time for the exact quantiles (``numpy.nanquantile``, bit for bit); the spill is laid out in
column tiles of that chunk width, so that a chunk is one contiguous read. The ``N x N`` gather
correlation is an output of ``8 N^2`` bytes per shot and component (16 MB for 2 shots at
``N = 1000``): it is computed a block of rows at a time from the spilled unit gathers (the
block and the chunk of the spill read for it within ``MIB``; ``ceil(8 N^2 x shots x
components / (MIB / 4))`` passes over the spill) and written into the file block by block
(:class:`pipeline.io.BlockVariable`), never held whole; the file, not the memory, grows as
``N^2``.

Per-cell statistics (dims ``throw, z, x``)
------------------------------------------
For each field ``f`` of ``volumetric_strain``, ``max_shear_strain`` (strain.nc) and ``vp``,
``vs``, ``rho`` (model.nc): ``f_mean``, ``f_std`` (sample standard deviation, ``ddof = 1``),
``f_sem`` (standard error of the mean ``f_std / sqrt(n)``), ``f_quantile`` (the scene's
``ensemble.quantiles``, linear interpolation as ``numpy.nanquantile``) and ``f_count``.

Cells that are rock in some realizations and not in others: a cell enters the statistics of
a field only in the realizations where it is rock and the value is finite (strain fields:
not NaN; model fields: ``rock_mask == 1``, so the air/water fill above the free surface never
mixes into rock statistics). ``f_count`` is that number of realizations ``n``; the mean and
quantiles are over those ``n`` values (defined for ``n >= 1``), the standard deviation and
SEM need ``n >= 2``; elsewhere they are NaN. The statistics are therefore conditional on the
cell being rock; ``rock_probability`` (the fraction of realizations in which the cell is rock)
says how often that is.

``fault_zone_probability`` is the fraction of all ``N`` realizations in which the cell is rock
and ``max_shear_strain > threshold_max_shear_strain`` or ``|volumetric_strain| >
threshold_volumetric_strain`` (the scene's ``ensemble.fault_zone_threshold``): an unconditional
probability (divide by ``rock_probability`` for the conditional one).

Convergence: ``f_sem_domain_mean(n_realizations, throw)`` is the mean over cells (with at
least two valid values) of the SEM computed from the first ``n`` realizations, in realization
order, for ``n = 1 .. N`` (NaN at ``n = 1``); ``f_sem_fault_zone_mean`` is the same over the
cells with a non-zero fault-zone probability. With independent realizations both decay as
``1 / sqrt(n)``.

Fault metrics per realization and throw (dims ``realization, throw``)
---------------------------------------------------------------------
See :mod:`pipeline.metrics`: ``fault_dip`` (line fitted to the main shear band, degrees from
the horizontal towards the hanging wall; ``fault_dip_lower`` / ``fault_dip_upper`` for the
lower and upper halves), ``fault_zone_width`` (perpendicular to the band, median along dip;
the profile along dip in ``fault_zone_width_profile(realization, throw, z)``), ``fault_throw``
(offset of marker-band boundaries), ``surface_throw`` (offset of the free surface),
``broken_bonds`` and ``broken_bond_fraction`` (from dem.nc), ``clamped_fraction`` (from
model.nc: the fraction of rock cells whose volumetric strain the rock-physics law clamped to
[-1, 1]), ``hanging_wall_subsidence`` (from dem.nc: median downward displacement over the
throw of the discs starting more than the domain height into the hanging wall; below
``metrics.MIN_SUBSIDENCE`` = 0.8 no fault formed, the hanging wall hangs: dip, width and
throw are NaN and ``fault_fit_flag`` is 4). Where no band is found the dip and width are
NaN, ``fault_fit_flag`` says why and ``fault_not_found_count(throw)`` counts those
realizations. For each metric ``m``:
``m_mean(throw)``, ``m_std(throw)`` over realizations (NaN-aware, ``ddof = 1``) and
``m_sem_decay(n_realizations, throw)``. A smaller dynamic friction gives a flatter fault
(the paper): compare ``fault_dip_mean`` between scenes (``friction_dynamic`` attribute).

Seismic (if shots.nc are given; dims ``shot, component, receiver, time``)
-------------------------------------------------------------------------
``traces_mean``, ``traces_std`` (trace-wise over realizations), ``rms_amplitude(realization,
shot, component, receiver)`` (RMS over time) with ``rms_amplitude_mean`` / ``_std``,
``trace_correlation_mean(shot, component, receiver)`` (zero-lag Pearson correlation of a
receiver's traces, averaged over all pairs of realizations),
``gather_correlation(realization, realization_other, shot, component)`` (Pearson correlation
of whole gathers between two realizations) and ``gather_correlation_mean(shot, component)``
(its mean over all pairs of realizations, from the sums of the unit gathers: the summary a
reader of a large ensemble takes without reading the ``N x N`` matrix).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import re
import warnings
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr
from numpy.typing import NDArray

from pipeline import metrics, stages
from pipeline.cli import stage_entry, stage_parser
from pipeline.config import Scene, load_scene
from pipeline.io import BlockVariable, InputError, global_attributes, read_dataset, write_dataset
from pipeline.streaming import (
    DEFAULT_BUDGET_BYTES,
    Moments,
    RowSpill,
    chunked_gram,
    chunked_nan_quantile,
    nan_quantile,
    row_blocks,
    tile_width_for,
)

LOG = logging.getLogger("pipeline.ensemble")

#: Kind (product) of a per-realization file the ensemble reads, from its ``stage`` global attribute.
KIND_OF_STAGE = {s: stages.stage(s).product for s in stages.stage("ensemble").upstream}
#: Per-realization files that may be among the inputs (a glob of r<k>/*.nc) but are not read.
IGNORED_STAGES = {"pack"}
#: Fields summarised per cell: name -> (kind of file, units, long name).
FIELDS = {
    "volumetric_strain": ("strain", "1", "relative volumetric strain (det F - 1)"),
    "max_shear_strain": ("strain", "1", "maximum shear strain (Green-Lagrange)"),
    "vp": ("model", "m s-1", "P-wave velocity"),
    "vs": ("model", "m s-1", "S-wave velocity"),
    "rho": ("model", "kg m-3", "density"),
}
FIELD_DIMS = ("throw", "z", "x")
STRAIN_FIELDS = tuple(f for f, (kind, *_) in FIELDS.items() if kind == "strain")
MODEL_FIELDS = tuple(f for f, (kind, *_) in FIELDS.items() if kind == "model")

#: What the ensemble reads of each kind of file; units and dimensions come from the writer's
#: specification (:func:`pipeline.stages.file_spec`), not from a copy here.
READS = {
    "strain": ("volumetric_strain", "max_shear_strain", "rock_mask", "marker_layer", "throw", "x", "z"),
    "model": ("vp", "vs", "rho", "rock_mask", "throw", "x", "z"),
    "shots": ("traces", "receiver_x", "source_x", "time"),
    "dem": ("broken_bonds_total", "throw"),
}
STRAIN_SPEC = stages.file_spec("grid", READS["strain"])
MODEL_SPEC = stages.file_spec("rockphys", READS["model"])
SHOTS_SPEC = stages.file_spec("seismic", READS["shots"])
DEM_SPEC = stages.file_spec("fault", READS["dem"])
SPECS = {"strain": STRAIN_SPEC, "model": MODEL_SPEC, "shots": SHOTS_SPEC, "dem": DEM_SPEC}

FloatArray = NDArray[np.float64]
#: Dimensions of the gather correlation between pairs of realizations.
GATHER_CORRELATION_DIMS = ("realization", "realization_other", "shot", "component")


# ---------------------------------------------------------------------------------------------
# Inputs
# ---------------------------------------------------------------------------------------------


@dataclass
class Realization:
    """The files of one realization, by kind, and its seed."""

    index: int
    seed: int | None = None
    files: dict[str, Path] = field(default_factory=dict)


def collect_inputs(paths: Iterable[str | Path], scene: Scene | None = None) -> list[Realization]:
    """Group per-realization files by their ``realization`` and ``stage`` attributes.

    Parameters
    ----------
    paths : iterable of str or Path
        strain.nc, model.nc, shots.nc, dem.nc files of any realizations, in any order.
    scene : Scene, optional
        Each file must agree with it on the scene key paths its writer depends on
        (:func:`pipeline.stages.sections_read`) and on its realization's seed. Without it,
        the files must agree with the scene recorded in the most downstream of them. Key
        paths a writer does not read may differ: a seismic edit re-runs only the seismic
        stage, and its shots.nc then sits beside model.nc files of the earlier scene.

    Returns
    -------
    list of Realization
        Sorted by realization index.

    Raises
    ------
    InputError
        A missing or unreadable file, an unknown stage, a file without a realization, the
        same kind twice for a realization, files of different scenes, a kind present for
        some realizations only, or no strain.nc at all.
    """
    groups: dict[int, Realization] = {}
    recorded: list[tuple[Path, str, dict]] = []
    parsed: dict[str, dict] = {}
    for raw in paths:
        path = Path(raw)
        if not path.is_file():
            raise InputError(f"{path}: no such file")
        attrs = _global_attributes(path)
        stage = attrs.get("stage")
        if stage in IGNORED_STAGES:
            LOG.info("%s: a %s file, not used by the ensemble", path, stage)
            continue
        if stage not in KIND_OF_STAGE:
            raise InputError(
                f"{path}: global attribute 'stage' is {stage!r}, expected one of "
                f"{', '.join(KIND_OF_STAGE)} (strain/model/shots/dem files)"
            )
        k = _realization_of(path, attrs)
        kind = KIND_OF_STAGE[stage]
        entry = groups.setdefault(k, Realization(k))
        if kind in entry.files:
            raise InputError(f"{path}: realization {k} already has a {kind} file ({entry.files[kind]})")
        entry.files[kind] = path
        if "seed" in attrs:
            entry.seed = int(attrs["seed"])
        if "scene" in attrs:
            text = str(attrs["scene"])
            if text not in parsed:  # the realizations of a scene record one text: parsed once
                parsed[text] = _recorded_scene(path, text)
            recorded.append((path, str(stage), parsed[text]))
    if not groups:
        raise InputError("no input files")
    _check_scenes(recorded, scene)
    realizations = [groups[k] for k in sorted(groups)]
    if scene is not None:
        for r in realizations:
            if r.seed is not None and r.index < len(scene.realizations.seeds) and r.seed != scene.seed_of(r.index):
                raise InputError(
                    f"{next(iter(r.files.values()))}: realization {r.index} has seed {r.seed}, "
                    f"the scene's realizations.seeds give {scene.seed_of(r.index)}"
                )
    kinds = set().union(*(r.files for r in realizations))
    for r in realizations:
        if "strain" not in r.files:
            raise InputError(f"realization {r.index}: no strain.nc among the inputs")
        missing = kinds - set(r.files)
        if missing:
            some = next(iter(r.files.values()))
            raise InputError(
                f"realization {r.index}: no {', '.join(sorted(missing))} file "
                f"(other realizations have one; e.g. beside {some})"
            )
    return realizations


def _global_attributes(path: Path) -> dict[str, object]:
    """A NetCDF file's global attributes, without reading (or decoding) its variables."""
    try:
        return global_attributes(path)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable NetCDF file ({exc})") from None


def _recorded_scene(path: Path, text: str) -> dict:
    import yaml

    from pipeline.config import SceneLoader

    try:
        raw = yaml.load(text, Loader=SceneLoader)  # noqa: S506 - SafeLoader subclass
    except yaml.YAMLError:
        raise InputError(f"{path}: global attribute 'scene' is not valid YAML") from None
    if not isinstance(raw, dict):
        raise InputError(f"{path}: global attribute 'scene' is not a mapping")
    return raw


def _check_scenes(recorded: list[tuple[Path, str, dict]], scene: Scene | None) -> None:
    """Every file agrees with ``scene`` (or the most downstream file) on what its writer read."""
    if not recorded:
        return
    if scene is not None:
        reference, ref_raw = "the scene given", scene.raw
    else:
        order = [s.name for s in stages.STAGES]
        ref_path, _, ref_raw = max(recorded, key=lambda item: order.index(item[1]))
        reference = str(ref_path)
    for path, stage, raw in recorded:
        for key in stages.sections_read(stage):
            if stages.depended_value(raw, key) != stages.depended_value(ref_raw, key):
                raise InputError(f"{path}: made with another scene: '{key}' differs from {reference}")


_REALIZATION_DIR = re.compile(r"^r(\d+)$")


def _realization_of(path: Path, attrs: dict) -> int:
    """Realization index of a file: its ``realization`` attribute, else its ``r<k>`` folder.

    The folder fallback (the results layout ``results/<scene>/r<k>/``) is for files of a
    stage that did not record the attribute; it is logged as a warning.
    """
    if "realization" in attrs:
        return int(attrs["realization"])
    match = _REALIZATION_DIR.match(path.resolve().parent.name)
    if match is None:
        raise InputError(f"{path}: global attribute 'realization' is missing (and the folder is not r<k>)")
    LOG.warning("%s: no 'realization' attribute; realization %s taken from the folder name", path, match.group(1))
    return int(match.group(1))


def _check_same(path: Path, name: str, ref: FloatArray, got: FloatArray) -> None:
    if ref.shape != got.shape or not np.allclose(ref, got, rtol=0, atol=1e-6 * max(1.0, np.abs(ref).max())):
        raise InputError(f"{path}: coordinate '{name}' differs from the first realization's")


# ---------------------------------------------------------------------------------------------
# NaN-aware statistics over axis 0 (realizations)
# ---------------------------------------------------------------------------------------------


def nan_stats(a: FloatArray, q: Sequence[float]) -> dict[str, FloatArray]:
    """Count, mean, sample std (ddof 1), SEM and quantiles over axis 0, ignoring NaN.

    Parameters
    ----------
    a : ndarray, shape (n, ...)
        Values, NaN where missing.
    q : sequence of float
        Quantile levels.

    Returns
    -------
    dict
        ``count`` (int64), ``mean`` (NaN where count 0), ``std`` and ``sem`` (NaN where
        count < 2), ``quantile`` (shape ``(len(q), ...)``).
    """
    a = np.asarray(a, float)
    count = np.isfinite(a).sum(axis=0)
    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(a, axis=0)
        std = np.nanstd(a, axis=0, ddof=1)
    std = np.where(count >= 2, std, np.nan)
    sem = np.where(count >= 2, std / np.sqrt(np.maximum(count, 1)), np.nan)
    return {
        "count": count.astype(np.int64),
        "mean": np.where(count >= 1, mean, np.nan),
        "std": std,
        "sem": sem,
        "quantile": nan_quantile(a, q),
    }


def running_sem(a: FloatArray) -> FloatArray:
    """SEM from the first ``n`` entries along axis 0, for ``n = 1 .. N``, ignoring NaN.

    Parameters
    ----------
    a : ndarray, shape (N, ...)
        Values, NaN where missing.

    Returns
    -------
    ndarray, shape (N, ...)
        ``out[n - 1]`` = sample std (ddof 1) / sqrt(count) of ``a[:n]``; NaN where fewer
        than two values. Welford's update, on values shifted by their overall mean.
    """
    a = np.asarray(a, float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        shift = np.nan_to_num(np.nanmean(a, axis=0))
    cnt = np.zeros(a.shape[1:])
    mean = np.zeros(a.shape[1:])
    m2 = np.zeros(a.shape[1:])
    out = np.full(a.shape, np.nan)
    for n in range(a.shape[0]):
        v = a[n] - shift
        ok = np.isfinite(v)
        cnt = cnt + ok
        delta = np.where(ok, v - mean, 0.0)
        mean = mean + np.where(ok, delta / np.maximum(cnt, 1), 0.0)
        m2 = m2 + np.where(ok, delta * (np.where(ok, v, 0.0) - mean), 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[n] = np.where(cnt >= 2, np.sqrt(m2 / (cnt - 1)) / np.sqrt(cnt), np.nan)
    return out


def _cell_mean(a: FloatArray, mask: NDArray[np.bool_] | None = None) -> FloatArray:
    """Mean over the trailing two (z, x) axes of the finite (and masked-in) values."""
    a = np.where(mask, a, np.nan) if mask is not None else a
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(a, axis=(-2, -1))


# ---------------------------------------------------------------------------------------------
# Seismic statistics
# ---------------------------------------------------------------------------------------------


#: The gather-correlation pass splits its budget in this many shares: the block of rows it
#: yields, the chunk of the spill read for it, the Gram rows of one shot and component
#: (within the block's share) and the writer's HDF5 chunk cache and compression buffers.
GRAM_SHARES = 4


class TraceStatistics:
    """Statistics of shot gathers over realizations, added one realization at a time.

    Memory is independent of the number of realizations ``N`` but for the ``N`` RMS arrays
    (shot, component, receiver): the trace-wise mean and M2 (:class:`pipeline.streaming.Moments`),
    the sums of the unit traces and unit gathers and of their squares (pair-averaged
    correlations without the pairs), and the unit gathers spilled to a temporary file
    (:class:`pipeline.streaming.RowSpill`), whose Gram matrix is the ``N x N`` gather correlation:
    :meth:`gather_correlation_blocks` yields it a block of rows at a time, each block and each
    chunk of the spill read for it within ``budget_bytes /`` :data:`GRAM_SHARES`.

    Parameters
    ----------
    shape : tuple of int
        (shot, component, receiver, time) of every gather.
    scratch : str or Path, optional
        Folder of the temporary spill (default: the system's temporary folder).
    budget_bytes : int
        Bytes for one block of gather-correlation rows and one chunk of the spill read for it.
    capacity : int, optional
        Most realizations to be added; given, the spill is tiled so that each chunk of the
        gather-correlation pass is one contiguous read (:class:`pipeline.streaming.RowSpill`).
    """

    def __init__(
        self,
        shape: tuple[int, ...],
        scratch: str | Path | None = None,
        budget_bytes: int = DEFAULT_BUDGET_BYTES,
        capacity: int | None = None,
    ) -> None:
        self.shape = tuple(shape)
        self.budget_bytes = budget_bytes
        self.moments = Moments(self.shape)
        self.rms: list[FloatArray] = []
        self.unit_sum = np.zeros(self.shape)
        self.unit_sq = np.zeros(self.shape[:-1])
        self.gather_sum = np.zeros(self.shape)
        self.gather_sq = np.zeros(self.shape[:2])
        tile = None if capacity is None else tile_width_for(capacity, budget_bytes // GRAM_SHARES, copies=1)
        self.spill = RowSpill(int(np.prod(self.shape)), scratch, capacity=capacity, tile_width=tile)

    @property
    def count(self) -> int:
        """Realizations added."""
        return len(self.rms)

    def add(self, traces: FloatArray) -> None:
        """Add the gather of one realization, shape (shot, component, receiver, time)."""
        t = np.asarray(traces, float)
        self.moments.add(t)
        self.rms.append(np.sqrt(np.mean(t**2, axis=-1)))
        self.unit_sum, self.unit_sq = _add_unit(t, self.unit_sum, self.unit_sq, axes=(-1,))
        self.gather_sum, self.gather_sq = _add_unit(t, self.gather_sum, self.gather_sq, axes=(-2, -1), spill=self.spill)

    def result(self) -> dict[str, FloatArray]:
        """The statistics but the ``N x N`` gather correlation (see :func:`trace_statistics`)."""
        n = self.count
        return {
            "mean": self.moments.mean_or_nan(),
            "std": self.moments.std(1),
            "rms": np.array(self.rms).reshape(n, *self.shape[:-1]),
            "correlation_mean": _pair_mean(self.unit_sum, self.unit_sq, n, axes=(-1,)),
            "gather_correlation_mean": _pair_mean(self.gather_sum, self.gather_sq, n, axes=(-2, -1)),
        }

    def gather_correlation_blocks(self) -> Iterator[tuple[int, FloatArray]]:
        """Rows ``r0:r1`` of the gather correlation ``(N, N, shot, component)``, one block at a time.

        Yields
        ------
        tuple
            ``(r0, block)``, ``block`` of shape ``(r1 - r0, N, shot, component)``: the zero-lag
            Pearson correlation of whole gathers (the Gram matrix of the spilled unit gathers).
        """
        n = self.count
        n_shot, n_comp = self.shape[:2]
        length = self.shape[2] * self.shape[3]
        share = self.budget_bytes // GRAM_SHARES
        for r0, r1 in row_blocks(n, 8 * n * n_shot * n_comp, share):
            block = np.empty((r1 - r0, n, n_shot, n_comp))
            for s in range(n_shot):
                for c in range(n_comp):
                    start = (s * n_comp + c) * length
                    block[:, :, s, c] = chunked_gram(self.spill, start, start + length, share, rows=(r0, r1))
            yield r0, block


def _add_unit(
    t: FloatArray, total: FloatArray, squares: FloatArray, axes: tuple[int, ...], spill: RowSpill | None = None
) -> tuple[FloatArray, FloatArray]:
    """Add the unit vectors of ``t`` over ``axes`` (centred, unit norm) to running sums; spill them too."""
    centred = t - t.mean(axis=axes, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = centred / np.sqrt(np.sum(centred**2, axis=axes, keepdims=True))  # NaN for a constant vector
    if spill is not None:
        spill.append(u)
    return total + u, squares + np.sum(u**2, axis=axes)


def _pair_mean(total: FloatArray, squares: FloatArray, n: int, axes: tuple[int, ...]) -> FloatArray:
    """Mean over the ``n (n - 1) / 2`` pairs of the dot products of unit vectors, from their sums.

    ``sum_{i<j} u_i . u_j = (|sum_i u_i|^2 - sum_i |u_i|^2) / 2``; NaN below two vectors.
    """
    if n < 2:
        return np.full(squares.shape, np.nan)
    return 0.5 * (np.sum(total**2, axis=axes) - squares) / (n * (n - 1) / 2)


def trace_statistics(traces: FloatArray, budget_bytes: int = DEFAULT_BUDGET_BYTES) -> dict[str, FloatArray]:
    """Statistics of shot gathers over realizations (through :class:`TraceStatistics`), in memory.

    Parameters
    ----------
    traces : ndarray, shape (N, shot, component, receiver, time)
    budget_bytes : int
        Block size of the gather-correlation pass.

    Returns
    -------
    dict
        ``mean``, ``std`` (ddof 1; NaN if N < 2) of shape (shot, component, receiver, time);
        ``rms`` (N, shot, component, receiver); ``correlation_mean`` (shot, component,
        receiver): zero-lag Pearson correlation of a receiver's traces averaged over pairs of
        realizations (NaN if N < 2 or a trace is constant); ``gather_correlation`` (N, N,
        shot, component): Pearson correlation of whole gathers; ``gather_correlation_mean``
        (shot, component): its mean over pairs of realizations.
    """
    t = np.asarray(traces, float)
    acc = TraceStatistics(t.shape[1:], budget_bytes=budget_bytes, capacity=t.shape[0])
    with acc.spill:
        for gather in t:
            acc.add(gather)
        out = acc.result()
        out["gather_correlation"] = np.concatenate([block for _, block in acc.gather_correlation_blocks()])
    return out


# ---------------------------------------------------------------------------------------------
# The ensemble
# ---------------------------------------------------------------------------------------------


def _attrs(units: str, long_name: str, cell_methods: str | None = None, **extra: object) -> dict:
    a: dict[str, object] = {"units": units, "long_name": long_name}
    if cell_methods is not None:
        a["cell_methods"] = cell_methods
    a.update(extra)
    return a


def _metric_scales(scene: Scene, x: FloatArray, z: FloatArray) -> tuple[float, float]:
    """Column distance range [near, far] of the throw measurement [m]."""
    h = float(np.median(np.diff(x))) if x.size > 1 else scene.grid.spacing
    near = max(10.0 * h, 0.1 * (z[-1] - z[0]))
    far = near + max(0.2 * (x[-1] - x[0]), 10.0 * h)
    return near, far


METRICS = {
    "fault_dip": ("degree", "dip of the main fault band from the horizontal towards the hanging wall"),
    "fault_dip_lower": ("degree", "dip of the lower half of the main fault band"),
    "fault_dip_upper": ("degree", "dip of the upper half of the main fault band"),
    "fault_zone_width": ("m", "fault-zone width perpendicular to the band (median along dip)"),
    "fault_throw": ("m", "throw measured on the marker-band boundaries"),
    "surface_throw": ("m", "offset of the free surface across the fault"),
    "broken_bonds": ("1", "number of broken bonds"),
    "broken_bond_fraction": ("1", "fraction of the initial bonds broken"),
    "clamped_fraction": ("1", "fraction of the rock cells whose volumetric strain the rock-physics law clamped"),
    "hanging_wall_subsidence": ("1", "median downward displacement of the hanging wall over the throw"),
}


def build_ensemble(
    scene: Scene,
    realizations: Sequence[Realization],
    budget_bytes: int = DEFAULT_BUDGET_BYTES,
    scratch: str | Path | None = None,
) -> xr.Dataset:
    """The ensemble dataset in memory, the ``N x N`` gather correlation included.

    :func:`streamed_ensemble` with its block variables put into the dataset: ``O(N^2)``
    memory for the gather correlation, for small ensembles and tests. The stage itself
    writes through :func:`streamed_ensemble`, one block at a time.

    Parameters
    ----------
    scene, realizations, budget_bytes, scratch
        As for :func:`streamed_ensemble`.

    Returns
    -------
    xarray.Dataset
        The contents of ``ensemble.nc`` (see the module docstring).
    """
    with streamed_ensemble(scene, realizations, budget_bytes, scratch) as (ds, blocks):
        for name, var in blocks.items():
            ds[name] = (var.dims, var.to_array(ds.sizes), dict(var.attrs))
    return ds


@contextlib.contextmanager
def streamed_ensemble(
    scene: Scene,
    realizations: Sequence[Realization],
    budget_bytes: int = DEFAULT_BUDGET_BYTES,
    scratch: str | Path | None = None,
) -> Iterator[tuple[xr.Dataset, dict[str, BlockVariable]]]:
    """Read the realizations' files one at a time; the ensemble dataset and its block variables.

    Memory does not grow with the number of realizations ``N`` except for the per-realization
    metrics (``N`` x throws scalars, the width profiles, RMS amplitudes: a few kB per
    realization): per-cell fields are streamed into Welford accumulators and a temporary
    spill (``N`` x fields x cells float64 on disk, in ``scratch``), from which the SEM decay is
    replayed and the exact quantiles are computed in chunks of ``budget_bytes``. The ``N x N``
    gather correlation (``8 N^2`` bytes per shot and component) is not in the dataset: it is a
    :class:`pipeline.io.BlockVariable` whose blocks of rows are computed from the spilled
    gathers while :func:`pipeline.io.write_dataset` writes them, so only as long as this
    context is open.

    Parameters
    ----------
    scene : Scene
        Gives the quantiles, the fault-zone thresholds and the fault's dip direction.
    realizations : sequence of Realization
        From :func:`collect_inputs`.
    budget_bytes : int
        Bytes for one chunk of the exact quantile passes, and for one block of gather
        correlation rows with the chunk of the spill read for it.
    scratch : str or Path, optional
        Folder of the temporary spill files (default: the system's temporary folder).

    Yields
    ------
    tuple
        The contents of ``ensemble.nc`` but the gather correlation (see the module docstring),
        and the block variables by name (``gather_correlation`` when shots are given).

    Raises
    ------
    InputError
        An input lacks a variable, has wrong units or dims, or its grid, throws or
        acquisition differ from the first realization's.
    """
    with contextlib.ExitStack() as keep:
        yield _ensemble_dataset(scene, realizations, budget_bytes, scratch, keep)


def _ensemble_dataset(
    scene: Scene,
    realizations: Sequence[Realization],
    budget_bytes: int,
    scratch: str | Path | None,
    keep: contextlib.ExitStack,
) -> tuple[xr.Dataset, dict[str, BlockVariable]]:
    """The body of :func:`streamed_ensemble`; the gathers' spill stays open until ``keep`` closes."""
    n_real = len(realizations)
    for r in realizations:
        if r.seed is None and 0 <= r.index < len(scene.realizations.seeds):
            r.seed = scene.seed_of(r.index)  # a file that did not record its seed
    q = tuple(float(v) for v in scene.ensemble.quantiles)
    thr_s = scene.ensemble.threshold_max_shear_strain
    thr_v = scene.ensemble.threshold_volumetric_strain
    dip_dir = scene.fault.dip_direction
    kinds = set(realizations[0].files)

    ref = read_dataset(realizations[0].files["strain"], STRAIN_SPEC, scene=scene)
    x, z, throws = (ref[c].values.astype(float) for c in ("x", "z", "throw"))
    coord_attrs = {c: dict(ref[c].attrs) for c in ("x", "z", "throw")}
    shape = (throws.size, z.size, x.size)
    field_names = [f for f, (k, *_) in FIELDS.items() if k in kinds]
    spills: dict[str, RowSpill] = {}
    rock_count = np.zeros(shape, np.int64)
    zone_count = np.zeros(shape, np.int64)
    near, far = _metric_scales(scene, x, z)
    metric = {m: np.full((n_real, throws.size), np.nan) for m in METRICS}
    width_profile = np.full((n_real, throws.size, z.size), np.nan)
    centre = {c: np.full((n_real, throws.size), np.nan) for c in ("fault_centre_x", "fault_centre_z")}
    fit_flag = np.zeros((n_real, throws.size), np.int8)
    have_surface = True  # every strain.nc has free_surface (else surface_throw is left out)
    shots_ref: xr.Dataset | None = None
    traces_acc: TraceStatistics | None = None
    if "shots" in kinds:
        time, resampled = common_time([_shots_header(r.files["shots"]) for r in realizations])

    with contextlib.ExitStack() as cleanup:
        for f in field_names:
            spills[f] = cleanup.enter_context(
                RowSpill(int(np.prod(shape)), scratch, n_real, tile_width_for(n_real, budget_bytes, copies=2))
            )
        for r_i, real in enumerate(realizations):
            s_path = real.files["strain"]
            s = ref if r_i == 0 else read_dataset(s_path, STRAIN_SPEC, scene=scene)
            for c, arr in (("x", x), ("z", z), ("throw", throws)):
                _check_same(s_path, c, arr, s[c].values.astype(float))
            mask = s["rock_mask"].values == 1
            rock_count += mask
            values = {f: np.where(mask, s[f].values.astype(float), np.nan) for f in STRAIN_FIELDS}
            with np.errstate(invalid="ignore"):
                zone_count += mask & (
                    (np.nan_to_num(values["max_shear_strain"], nan=-np.inf) > thr_s)
                    | (np.abs(np.nan_to_num(values["volumetric_strain"], nan=0.0)) > thr_v)
                )
            if "model" in real.files:
                m_path = real.files["model"]
                m = read_dataset(m_path, MODEL_SPEC, scene=scene)
                for c, arr in (("x", x), ("z", z), ("throw", throws)):
                    _check_same(m_path, c, arr, m[c].values.astype(float))
                m_rock = m["rock_mask"].values == 1
                for f in MODEL_FIELDS:
                    values[f] = np.where(m_rock, m[f].values.astype(float), np.nan)
                if "volumetric_strain_clamped_fraction" in m:
                    metric["clamped_fraction"][r_i] = m["volumetric_strain_clamped_fraction"].values.astype(float)
                del m
            for f in field_names:
                spills[f].append(values[f])
            # Fault metrics, per throw
            shear = values["max_shear_strain"]
            marker = np.where(mask, s["marker_layer"].values, -1)
            surface = s["free_surface"].values if "free_surface" in s else None
            have_surface = have_surface and surface is not None
            for t_i in range(throws.size):
                fit = metrics.fit_fault_band(x, z, shear[t_i], thr_s, dip_dir)
                width, profile = metrics.band_width(x, z, shear[t_i], thr_s, fit)
                throw_m, _ = metrics.marker_throw(x, z, marker[t_i], fit, dip_dir, near=near, far=far)
                metric["fault_dip"][r_i, t_i] = fit.dip
                metric["fault_dip_lower"][r_i, t_i] = fit.dip_lower
                metric["fault_dip_upper"][r_i, t_i] = fit.dip_upper
                metric["fault_zone_width"][r_i, t_i] = width
                metric["fault_throw"][r_i, t_i] = throw_m
                width_profile[r_i, t_i] = profile
                fit_flag[r_i, t_i] = fit.flag
                centre["fault_centre_x"][r_i, t_i] = fit.x_c
                centre["fault_centre_z"][r_i, t_i] = fit.z_c
                if surface is not None:
                    metric["surface_throw"][r_i, t_i] = metrics.surface_throw(
                        x, surface[t_i], fit, dip_dir, near=near, far=far
                    )
            del s, values, shear, marker
            if "dem" in real.files:
                d_path = real.files["dem"]
                d = read_dataset(d_path, DEM_SPEC, scene=scene)
                d_throw = d["throw"].values.astype(float)
                total = d["broken_bonds_total"].values.astype(float)
                n_bonds = _initial_bonds(d)
                f = scene.fault
                positions = "x" in d and "z" in d  # particle positions: the hanging wall's motion
                d_x0, d_z0 = (d["x"].values[0], d["z"].values[0]) if positions else (None, None)
                for t_i, t in enumerate(throws):
                    hit = np.nonzero(np.isclose(d_throw, t, rtol=0, atol=1e-6 * max(1.0, abs(t))))[0]
                    if hit.size:
                        metric["broken_bonds"][r_i, t_i] = total[hit[0]]
                        if n_bonds:
                            metric["broken_bond_fraction"][r_i, t_i] = total[hit[0]] / n_bonds
                        if not positions:
                            continue
                        sub = metrics.hanging_wall_subsidence(
                            d_x0,
                            d_z0,
                            d["z"].values[hit[0]],
                            float(t),
                            f.x0,
                            scene.domain.height,
                            1.0 if dip_dir == "right" else -1.0,
                        )
                        sub = sub if f.direction == "normal" else -sub
                        metric["hanging_wall_subsidence"][r_i, t_i] = sub
                        if metrics.no_fault_where_hanging(metrics.NO_FIT, sub).flag == metrics.FLAG_HANGING:
                            for m in ("fault_dip", "fault_dip_lower", "fault_dip_upper", "fault_zone_width"):
                                metric[m][r_i, t_i] = math.nan
                            for m in ("fault_throw", "surface_throw"):
                                metric[m][r_i, t_i] = math.nan
                            for c in centre.values():
                                c[r_i, t_i] = math.nan
                            width_profile[r_i, t_i] = math.nan
                            fit_flag[r_i, t_i] = metrics.FLAG_HANGING
            if "shots" in real.files:
                p_path = real.files["shots"]
                p = read_dataset(p_path, SHOTS_SPEC, scene=scene)
                if shots_ref is None:
                    shots_ref = p  # the first realization's acquisition (one file: bounded)
                    traces_acc = TraceStatistics(
                        (*p["traces"].shape[:-1], time.size), scratch, budget_bytes, capacity=n_real
                    )
                    keep.callback(traces_acc.spill.close)
                else:
                    for c in ("receiver_x", "source_x"):
                        _check_same(p_path, c, shots_ref[c].values.astype(float), p[c].values.astype(float))
                    if list(p["component"].values) != list(shots_ref["component"].values):
                        raise InputError(f"{p_path}: components differ from the first realization's")
                traces_acc.add(on_time_axis(p["time"].values.astype(float), p["traces"].values.astype(float), time))
                del p
            if r_i == 0:
                ref = None  # the first strain.nc is not kept
            LOG.debug("realization %d: %s", real.index, ", ".join(f"{k}={v.name}" for k, v in real.files.items()))

        # Per-cell statistics: replay the spill for the SEM decay, then exact chunked quantiles
        ever_zone = zone_count > 0
        cell_stats: dict[str, dict[str, FloatArray]] = {}
        sem_curves: dict[str, tuple[FloatArray, FloatArray]] = {}
        for f in field_names:
            moments = Moments(shape)
            domain = np.full((n_real, throws.size), np.nan)
            zone = np.full((n_real, throws.size), np.nan)
            for i, row in enumerate(spills[f].iter_rows(budget_bytes)):
                moments.add(row.reshape(shape))
                sem_n = moments.sem()
                domain[i] = _cell_mean(sem_n)
                zone[i] = _cell_mean(sem_n, ever_zone)
            sem_curves[f] = (domain, zone)
            quantile = chunked_nan_quantile(spills[f], q, budget_bytes).reshape(len(q), *shape)
            spills[f].close()
            cell_stats[f] = {
                "count": moments.count,
                "mean": moments.mean_or_nan(),
                "std": moments.std(1),
                "sem": moments.sem(),
                "quantile": quantile,
            }
        trace_stats = traces_acc.result() if traces_acc is not None else None
    LOG.debug("ensemble statistics of %d realizations (chunk budget %.0f MiB)", n_real, budget_bytes / 2**20)

    coords = {
        "realization": (
            "realization",
            np.array([r.index for r in realizations], np.int32),
            _attrs("1", "realization index", standard_name="realization"),
        ),
        "seed": (
            "realization",
            np.array([-1 if r.seed is None else r.seed for r in realizations], np.int64),
            _attrs("1", "random seed of the realization"),
        ),
        "throw": ("throw", throws, {**coord_attrs["throw"], **_attrs("m", "vertical throw of the fault")}),
        "z": (
            "z",
            z,
            {
                **coord_attrs["z"],
                "units": "m",
                "long_name": coord_attrs["z"].get("long_name", "height above the model base"),
            },
        ),
        "x": (
            "x",
            x,
            {**coord_attrs["x"], "units": "m", "long_name": coord_attrs["x"].get("long_name", "horizontal position")},
        ),
        "quantile": ("quantile", np.array(q), _attrs("1", "quantile level over realizations")),
        "n_realizations": (
            "n_realizations",
            np.arange(1, n_real + 1, dtype=np.int32),
            _attrs("1", "number of realizations used (the first n)"),
        ),
    }
    data: dict[str, tuple] = {}
    over = "realization"
    for f, st in cell_stats.items():
        _, units, name = FIELDS[f]
        valid = f"(over the realizations where the cell is rock with a finite value, {f}_count)"
        data[f"{f}_mean"] = (FIELD_DIMS, st["mean"], _attrs(units, f"ensemble mean of {name}", f"{over}: mean {valid}"))
        data[f"{f}_std"] = (
            FIELD_DIMS,
            st["std"],
            _attrs(
                units,
                f"ensemble standard deviation of {name}",
                f"{over}: standard_deviation {valid}",
                comment="sample standard deviation (ddof = 1); NaN where fewer than 2 valid realizations",
            ),
        )
        data[f"{f}_sem"] = (
            FIELD_DIMS,
            st["sem"],
            _attrs(
                units,
                f"standard error of the ensemble mean of {name}",
                f"{over}: standard_deviation {valid}",
                comment="std / sqrt(count)",
            ),
        )
        data[f"{f}_quantile"] = (
            ("quantile", *FIELD_DIMS),
            st["quantile"],
            _attrs(
                units,
                f"ensemble quantiles of {name}",
                comment=(
                    f"quantile over the realizations where the cell is rock with a finite value ({f}_count), "
                    "linear interpolation between order statistics (numpy.nanquantile 'linear'); the level is "
                    "the quantile coordinate; no cell_methods: CF has no quantile method"
                ),
            ),
        )
        data[f"{f}_count"] = (
            FIELD_DIMS,
            st["count"].astype(np.int32),
            _attrs("1", f"number of realizations in which the cell is rock with a finite {name}", f"{over}: sum"),
        )
    rock_p = rock_count / n_real
    data["rock_probability"] = (
        FIELD_DIMS,
        rock_p,
        _attrs("1", "fraction of realizations in which the cell is rock", f"{over}: mean"),
    )
    zone_p = zone_count / n_real
    data["fault_zone_probability"] = (
        FIELD_DIMS,
        zone_p,
        _attrs(
            "1",
            "fraction of realizations in which the cell is in the fault zone",
            f"{over}: mean",
            comment=(
                f"fault zone: rock and max_shear_strain > {thr_s} or |volumetric_strain| > {thr_v}; "
                "denominator: all realizations"
            ),
        ),
    )
    for f, (sem_domain, sem_zone) in sem_curves.items():
        _, units, name = FIELDS[f]
        data[f"{f}_sem_domain_mean"] = (
            ("n_realizations", "throw"),
            sem_domain,
            _attrs(
                units,
                f"mean over cells of the SEM of {name} from the first n realizations",
            ),
        )
        data[f"{f}_sem_fault_zone_mean"] = (
            ("n_realizations", "throw"),
            sem_zone,
            _attrs(
                units,
                f"mean over fault-zone cells of the SEM of {name} from the first n realizations",
                comment="mean over the cells where fault_zone_probability > 0",
            ),
        )
    # Metrics
    have_dem = "dem" in kinds
    for m, (units, name) in METRICS.items():
        if (m.startswith("broken_bond") or m == "hanging_wall_subsidence") and not have_dem:
            continue
        if m == "clamped_fraction" and "model" not in kinds:
            continue
        if m == "surface_throw" and not have_surface:
            continue
        vals = metric[m]
        st = nan_stats(vals, q)
        data[m] = (("realization", "throw"), vals, _attrs(units, name))
        data[f"{m}_mean"] = (("throw",), st["mean"], _attrs(units, f"ensemble mean of the {name}", f"{over}: mean"))
        data[f"{m}_std"] = (
            ("throw",),
            st["std"],
            _attrs(
                units, f"ensemble standard deviation of the {name}", f"{over}: standard_deviation", comment="ddof = 1"
            ),
        )
        data[f"{m}_sem_decay"] = (
            ("n_realizations", "throw"),
            running_sem(vals),
            _attrs(
                units, f"SEM of the ensemble mean {name} from the first n realizations", f"{over}: standard_deviation"
            ),
        )
    data["fault_zone_width_profile"] = (
        ("realization", "throw", "z"),
        width_profile,
        _attrs("m", "fault-zone width perpendicular to the band, per height along dip"),
    )
    data["fault_fit_flag"] = (
        ("realization", "throw"),
        fit_flag,
        _attrs(
            "1",
            "quality flag of the fault-band fit",
            flag_values=np.arange(5, dtype=np.int8),
            flag_meanings=metrics.FLAG_MEANINGS,
        ),
    )
    data["fault_not_found_count"] = (
        ("throw",),
        (fit_flag != metrics.FLAG_OK).sum(axis=0).astype(np.int32),
        _attrs(
            "1",
            "realizations in which no fault band was found (fault_dip NaN; fault_fit_flag says why)",
            f"{over}: sum",
        ),
    )
    data["fault_centre_x"] = (
        ("realization", "throw"),
        centre["fault_centre_x"],
        _attrs("m", "x of the weighted centre of the fitted fault line"),
    )
    data["fault_centre_z"] = (
        ("realization", "throw"),
        centre["fault_centre_z"],
        _attrs("m", "height of the weighted centre of the fitted fault line"),
    )
    blocks: dict[str, BlockVariable] = {}
    if trace_stats is not None and shots_ref is not None:
        _add_seismic(data, coords, trace_stats, shots_ref, time, resampled)
        blocks["gather_correlation"] = BlockVariable(
            GATHER_CORRELATION_DIMS,
            _attrs("1", "zero-lag correlation of whole shot gathers between two realizations"),
            traces_acc.gather_correlation_blocks,
        )
    ds = xr.Dataset(data, coords=coords)
    ds.attrs.update(_global_attrs(scene, realizations, thr_s, thr_v, near, far))
    return ds, blocks


def _initial_bonds(d: xr.Dataset) -> float:
    for key in ("n_bonds_initial", "bonds_total"):
        if key in d.variables:
            return float(np.asarray(d[key].values).ravel()[0])
        if key in d.attrs:
            return float(d.attrs[key])
    return 0.0


def _shots_header(path: Path) -> tuple[Path, FloatArray, tuple[int, ...]]:
    """Time axis [s] and traces shape of a shots.nc, without reading the traces."""
    try:
        with xr.open_dataset(path, engine="netcdf4", decode_times=False) as handle:
            missing = [v for v in ("traces", "time") if v not in handle.variables]
            header = (path, handle["time"].values.astype(float), tuple(handle["traces"].shape)) if not missing else None
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable NetCDF file ({exc})") from None
    if header is None:
        raise InputError(f"{path}: required variable '{missing[0]}' is missing")
    return header


def common_time(headers: Sequence[tuple[Path, FloatArray, tuple[int, ...]]]) -> tuple[FloatArray, bool]:
    """The time axis all realizations' gathers are put on.

    Parameters
    ----------
    headers : sequence of (path, time, traces shape)
        ``time`` (nt,) [s] and the (shot, component, receiver, nt) shape of each realization's traces.

    Returns
    -------
    time : ndarray
        The realizations' own axis when they all agree; otherwise the axis of the coarsest
        sampling interval, cut to the shortest record.
    resampled : bool
        Whether any realization must be resampled (:func:`on_time_axis`).

    Raises
    ------
    InputError
        Gathers of different shapes (other than their length in time) or records that
        do not start at the same time.
    """
    first_path, t_ref, shape_ref = headers[0]
    for path, t, shape in headers[1:]:
        if shape[:-1] != shape_ref[:-1]:
            raise InputError(f"{path}: traces of shape {shape} do not match {shape_ref} of {first_path}")
        if not math.isclose(t[0], t_ref[0], rel_tol=0, abs_tol=1e-9 + 1e-6 * abs(t_ref[0])):
            raise InputError(f"{path}: record starts at {t[0]} s, {first_path} at {t_ref[0]} s")
    if all(t.shape == t_ref.shape and np.allclose(t, t_ref, rtol=1e-9, atol=1e-12) for _, t, _ in headers):
        return t_ref, False
    dts = [float(np.median(np.diff(t))) for _, t, _ in headers]
    coarse = int(np.argmax(dts))
    end = min(float(t[-1]) for _, t, _ in headers)
    t_common = headers[coarse][1]
    t_common = t_common[t_common <= end + 1e-12]
    LOG.warning(
        "shot gathers sampled differently (dt %s s): resampled onto dt = %.4g s, %d samples",
        ", ".join(f"{d:.4g}" for d in sorted(set(dts))),
        dts[coarse],
        t_common.size,
    )
    return t_common, True


def on_time_axis(t: FloatArray, traces: FloatArray, t_common: FloatArray) -> FloatArray:
    """Traces (..., nt) sampled at ``t`` on the axis ``t_common``.

    The traces themselves where the axes agree; otherwise by cubic-spline interpolation (a
    band-limited trace sampled far above its Nyquist rate, as the FD time steps are, is
    interpolated to well below 1e-3 of its amplitude).
    """
    if t.shape == t_common.shape and np.allclose(t, t_common, rtol=1e-9, atol=1e-12):
        return traces
    from scipy.interpolate import make_interp_spline

    return make_interp_spline(t, traces, k=3, axis=-1)(t_common)


def common_time_axis(gathers: Sequence[tuple[Path, FloatArray, FloatArray]]) -> tuple[FloatArray, FloatArray, bool]:
    """Stack gathers of all realizations on one time axis (:func:`common_time`, :func:`on_time_axis`).

    Parameters
    ----------
    gathers : sequence of (path, time, traces)
        ``time`` (nt,) [s] and ``traces`` (shot, component, receiver, nt) per realization.

    Returns
    -------
    time : ndarray
        The common axis.
    traces : ndarray, shape (N, shot, component, receiver, nt)
        Traces on ``time``.
    resampled : bool
        Whether any realization was resampled.

    Raises
    ------
    InputError
        Gathers of different shapes (other than their length in time) or records that
        do not start at the same time.
    """
    time, resampled = common_time([(p, t, tr.shape) for p, t, tr in gathers])
    return time, np.stack([on_time_axis(t, tr, time) for _, t, tr in gathers]), resampled


def _add_seismic(
    data: dict, coords: dict, st: dict[str, FloatArray], ref: xr.Dataset, time: FloatArray, resampled: bool
) -> None:
    units = str(ref["traces"].attrs.get("units", "1"))
    comp = (
        [str(c) for c in ref["component"].values]
        if "component" in ref.coords
        else [str(i) for i in range(st["mean"].shape[1])]
    )
    coords["component"] = ("component", np.array(comp, dtype=object), _attrs("1", "receiver component"))
    for c in ("shot", "receiver"):
        vals = ref[c].values if c in ref.coords else np.arange(ref.sizes[c])
        coords[c] = (c, vals, _attrs("1", f"{c} index"))
    if "component_units" in ref:
        data["component_units"] = (
            ("component",),
            np.array([str(u) for u in ref["component_units"].values], dtype=object),
            _attrs("1", "units of each component's traces (as in shots.nc)"),
        )
    coords["time"] = (
        "time",
        time,
        _attrs(
            "s",
            "time after source ignition",
            comment=(
                "traces of differently sampled realizations resampled here (cubic spline)"
                if resampled
                else "the realizations' common sampling"
            ),
        ),
    )
    coords["receiver_x"] = ("receiver", ref["receiver_x"].values, _attrs("m", "receiver position x"))
    coords["source_x"] = ("shot", ref["source_x"].values, _attrs("m", "source position x"))
    coords["realization_other"] = (
        "realization_other",
        coords["realization"][1],
        _attrs("1", "realization index (second of a pair)"),
    )
    dims = ("shot", "component", "receiver", "time")
    data["traces_mean"] = (dims, st["mean"], _attrs(units, "ensemble mean of the traces", "realization: mean"))
    data["traces_std"] = (
        dims,
        st["std"],
        _attrs(
            units, "ensemble standard deviation of the traces", "realization: standard_deviation", comment="ddof = 1"
        ),
    )
    data["rms_amplitude"] = (
        ("realization", *dims[:3]),
        st["rms"],
        _attrs(units, "RMS amplitude of the trace", "time: root_mean_square"),
    )
    rms_st = nan_stats(st["rms"], (0.5,))
    data["rms_amplitude_mean"] = (
        dims[:3],
        rms_st["mean"],
        _attrs(units, "ensemble mean of the RMS trace amplitude", "time: root_mean_square realization: mean"),
    )
    data["rms_amplitude_std"] = (
        dims[:3],
        rms_st["std"],
        _attrs(
            units,
            "ensemble standard deviation of the RMS trace amplitude",
            "time: root_mean_square realization: standard_deviation",
        ),
    )
    data["trace_correlation_mean"] = (
        dims[:3],
        st["correlation_mean"],
        _attrs(
            "1",
            "zero-lag correlation of a receiver's traces, mean over pairs of realizations",
            "realization: mean (over all pairs of realizations)",
        ),
    )
    data["gather_correlation_mean"] = (
        dims[:2],
        st["gather_correlation_mean"],
        _attrs(
            "1",
            "zero-lag correlation of whole shot gathers, mean over pairs of realizations",
            "realization: mean (over all pairs of realizations)",
            comment="the mean of gather_correlation off its diagonal, from the sums of the unit gathers",
        ),
    )


def _global_attrs(
    scene: Scene, realizations: Sequence[Realization], thr_s: float, thr_v: float, near: float, far: float
) -> dict[str, object]:
    frictions = {name: m.friction_dynamic for name, m in scene.materials.items()}
    return {
        "title": f"ensemble statistics of scene {scene.name} over {len(realizations)} realizations",
        "n_realizations": len(realizations),
        "realizations": " ".join(str(r.index) for r in realizations),
        "seeds": " ".join(str(r.seed) for r in realizations),
        "input_paths": "; ".join(str(p) for r in realizations for p in r.files.values()),
        "threshold_max_shear_strain": float(thr_s),
        "threshold_volumetric_strain": float(thr_v),
        "quantiles": " ".join(str(v) for v in scene.ensemble.quantiles),
        "fault_dip_imposed": float(scene.fault.dip),
        "fault_dip_direction": scene.fault.dip_direction,
        "friction_dynamic": "; ".join(f"{k}: {v}" for k, v in frictions.items()),
        "friction_dynamic_min": float(min(frictions.values())),
        "throw_columns_near": float(near),
        "throw_columns_far": float(far),
        "masking": (
            "per-cell statistics use only the realizations where the cell is rock with a finite "
            "value (count in <field>_count); mean and quantiles need 1, std and SEM 2 values"
        ),
    }


def _run(args: argparse.Namespace) -> None:
    scene = load_scene(args.scene)
    realizations = collect_inputs(args.files, scene)
    with xr.open_dataset(realizations[0].files["strain"], engine="netcdf4") as handle:
        name = handle.attrs.get("scene_name")
    if name is not None and name != scene.name:
        raise InputError(f"{realizations[0].files['strain']}: from scene '{name}', not '{scene.name}'")
    if args.memory_budget <= 0:
        raise InputError(f"--memory-budget must be positive, got {args.memory_budget} MiB")
    inputs = [p for r in realizations for p in r.files.values()]
    budget = int(args.memory_budget * 2**20)
    with streamed_ensemble(scene, realizations, budget, args.scratch) as (ds, blocks):
        write_dataset(ds, args.out, stage="ensemble", scene=scene, inputs=inputs, blocks=blocks)
    fin = ds["fault_dip"].isel(throw=-1).values
    LOG.debug(
        "wrote %s: %d realizations; dip at throw %.1f m: %s deg",
        args.out,
        len(realizations),
        float(ds["throw"][-1]),
        ", ".join("nan" if not math.isfinite(v) else f"{v:.1f}" for v in fin),
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m pipeline.ensemble``; returns the exit code."""
    parser = stage_parser(
        "ensemble", "Ensemble statistics, fault metrics and trace statistics over the realizations of a scene."
    )
    parser.add_argument(
        "--memory-budget",
        type=float,
        default=DEFAULT_BUDGET_BYTES / 2**20,
        metavar="MIB",
        help="MiB for a chunk of the exact quantile passes and a block of gather correlations (default %(default)g)",
    )
    parser.add_argument(
        "--scratch",
        type=Path,
        default=None,
        help="folder of the temporary spill files (N x one realization's fields and gathers; default: TMPDIR)",
    )
    parser.add_argument(
        "files", nargs="+", metavar="FILE", help="per-realization strain.nc, model.nc, shots.nc and dem.nc files"
    )
    return stage_entry(_run, parser, argv)


if __name__ == "__main__":
    raise SystemExit(main())
