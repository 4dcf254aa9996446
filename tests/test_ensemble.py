"""Stage ``ensemble``: statistics against numpy, fault metrics on synthetic fields, CLI behaviour.

The per-realization inputs are synthetic files that follow docs/contracts.md (written with
pipeline.io.write_dataset): a Gaussian shear band along a fault of known dip from the
basement fault tip, the hanging wall lowered by the throw (free surface and marker bands),
cells above the free surface masked, and random holes so that some cells are rock in some
realizations and not in others.
"""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline import ensemble, grid, metrics, streaming
from pipeline.io import write_dataset

MARKER_THICKNESS = 10.0  # [m] initial thickness of the synthetic marker bands
BAND_SIGMA = 3.0  # [m] Gaussian half-width of the synthetic shear band


def _a(units: str, long_name: str) -> dict[str, str]:
    return {"units": units, "long_name": long_name}


def gaussian_band(xx, zz, x0, dip, side, sigma, amplitude):
    """Gaussian band along the fault through (x0, 0) dipping ``dip`` towards ``side`` (+1: right).

    A fault dipping right (hanging wall right) rises to the left. Returns the band and the
    signed distance from the fault plane (negative in the hanging wall for side = +1).
    """
    t = math.radians(dip)
    dist = -(xx - x0) * math.sin(t) - side * zz * math.cos(t)
    return amplitude * np.exp(-(dist**2) / (2 * sigma**2)), dist


def synthetic_fields(scene, dip: float, rng: np.random.Generator, holes: float = 0.02) -> dict:
    """Strain-like fields on the scene's grid: dict of arrays (throw, z, x) and coordinates."""
    h = scene.grid.spacing
    w = scene.grid.window
    x = np.arange(w.x_min + h / 2, w.x_max, h)
    z = np.arange(w.z_min + h / 2, w.z_max, h)
    throws = np.array(scene.snapshots.throws)
    zz, xx = np.meshgrid(z, x, indexing="ij")
    side = 1.0 if scene.fault.dip_direction == "right" else -1.0
    x0 = scene.fault.x0
    shape = (throws.size, z.size, x.size)
    out = {k: np.zeros(shape) for k in ("eps", "shear")}
    out["marker"] = np.zeros(shape, np.int32)
    out["rock"] = np.zeros(shape, np.int8)
    out["surface"] = np.zeros((throws.size, x.size))
    height = scene.domain.height
    for i, t in enumerate(throws):
        band, dist = gaussian_band(xx, zz, x0, dip, side, BAND_SIGMA, 0.1 + 0.03 * t)
        hanging = side * dist < 0
        surface_col = np.where(side * (x - (x0 - side * height / math.tan(math.radians(dip)))) > 0, height - t, height)
        rock = zz < surface_col[None, :]
        rock &= rng.random(zz.shape) > holes
        z_initial = np.where(hanging, zz + t, zz)
        out["shear"][i] = np.where(rock, band + rng.uniform(0, 0.01, zz.shape), np.nan)
        out["eps"][i] = np.where(rock, -0.5 * band * np.sign(dist) + rng.normal(0, 0.002, zz.shape), np.nan)
        out["marker"][i] = np.where(rock, np.floor(z_initial / MARKER_THICKNESS).astype(np.int32), -1)
        out["rock"][i] = rock
        out["surface"][i] = surface_col
    out.update(x=x, z=z, throws=throws)
    return out


def grid_coords(f: dict) -> dict:
    return {
        "throw": ("throw", f["throws"], _a("m", "vertical throw")),
        "z": ("z", f["z"], {**_a("m", "height above the model base"), "positive": "up"}),
        "x": ("x", f["x"], _a("m", "horizontal position")),
    }


def write_realization(
    folder: Path,
    scene,
    k: int,
    dip: float,
    *,
    shots: bool = True,
    dem: bool = True,
    holes: float = 0.02,
    shot_size: tuple[int, int] = (12, 120),
) -> list[Path]:
    """Write strain.nc, model.nc (and shots.nc, dem.nc) of realization ``k``; return the paths.

    ``shot_size`` is (receivers, time samples) of each of the two shots.
    """
    rng = np.random.default_rng(100 + k)
    f = synthetic_fields(scene, dip, rng, holes)
    dims = ("throw", "z", "x")
    folder = Path(folder) / f"r{k}"
    strain = xr.Dataset(
        {
            "volumetric_strain": (dims, f["eps"], _a("1", "relative volumetric strain")),
            "max_shear_strain": (dims, f["shear"], _a("1", "maximum shear strain")),
            "solid_fraction": (dims, 0.85 * f["rock"], _a("1", "solid fraction")),
            "material": (dims, np.where(f["rock"] == 1, 0, -1).astype(np.int32), _a("1", "material")),
            "marker_layer": (dims, f["marker"], _a("1", "marker band index")),
            "rock_mask": (dims, f["rock"], _a("1", "rock mask")),
            "free_surface": (("throw", "x"), f["surface"], _a("m", "free surface height")),
        },
        coords=grid_coords(f),
    )
    paths = [write_dataset(strain, folder / "strain.nc", stage="grid", scene=scene, realization=k)]
    e = np.nan_to_num(f["eps"])
    vp = 3000.0 * np.where(e < 0, -0.25 * e**2 - 0.5 * e + 1, 0.25 * e**2 - 0.5 * e + 1)
    rock = f["rock"] == 1
    model = xr.Dataset(
        {
            "vp": (dims, np.where(rock, vp, 0.0), _a("m s-1", "P velocity")),
            "vs": (dims, np.where(rock, vp / math.sqrt(3), 0.0), _a("m s-1", "S velocity")),
            "rho": (dims, np.where(rock, 2300.0 / (1 + e), 0.0), _a("kg m-3", "density")),
            "rock_mask": (dims, f["rock"], _a("1", "rock mask")),
            "volumetric_strain_clamped_count": (
                ("throw",),
                np.zeros(f["throws"].size, np.int64),
                _a("1", "clamped cells"),
            ),
        },
        coords=grid_coords(f),
    )
    paths.append(
        write_dataset(model, folder / "model.nc", stage="rockphys", scene=scene, realization=k, inputs=[paths[0]])
    )
    if shots:
        paths.append(
            write_dataset(
                synthetic_shots(rng, k, n_rec=shot_size[0], nt=shot_size[1]),
                folder / "shots.nc",
                stage="seismic",
                scene=scene,
                realization=k,
            )
        )
    if dem:
        throws = np.concatenate([[0.0], f["throws"]])
        d = xr.Dataset(
            {
                "broken_bonds_total": (("throw",), (5 * throws + k).astype(np.int64), _a("1", "broken bonds so far")),
                "n_bonds_initial": ((), 1000, _a("1", "bonds in the settled packing")),
            },
            coords={"throw": ("throw", throws, _a("m", "vertical throw"))},
        )
        paths.append(write_dataset(d, folder / "dem.nc", stage="fault", scene=scene, realization=k))
    return paths


def synthetic_shots(rng: np.random.Generator, k: int, n_shot: int = 2, n_rec: int = 12, nt: int = 120) -> xr.Dataset:
    """Shot gathers: a Ricker arrival whose time depends on the realization, plus noise."""
    t = np.arange(nt) * 2e-3
    rx = np.linspace(10.0, 230.0, n_rec)
    sx = np.array([60.0, 180.0][:n_shot])
    f0 = 25.0
    traces = np.zeros((n_shot, 1, n_rec, nt))
    for s in range(n_shot):
        t0 = 0.05 + np.abs(rx - sx[s]) / 3000.0 + 0.002 * k * (rx > 120)
        arg = (np.pi * f0 * (t[None, :] - t0[:, None])) ** 2
        traces[s, 0] = (1 - 2 * arg) * np.exp(-arg) + rng.normal(0, 0.05, (n_rec, nt))
    wavelet = (1 - 2 * (np.pi * f0 * (t - 0.04)) ** 2) * np.exp(-((np.pi * f0 * (t - 0.04)) ** 2))
    return xr.Dataset(
        {
            "traces": (("shot", "component", "receiver", "time"), traces, _a("1", "pressure")),
            "wavelet": (("time",), wavelet, _a("1", "Ricker wavelet")),
            "source_x": (("shot",), sx, _a("m", "source x")),
            "source_depth": (("shot",), np.full(n_shot, 2.0), _a("m", "source depth")),
            "receiver_x": (("receiver",), rx, _a("m", "receiver x")),
            "receiver_depth": (("receiver",), np.full(n_rec, 2.0), _a("m", "receiver depth")),
        },
        coords={
            "time": ("time", t, _a("s", "time")),
            "component": ("component", np.array(["pressure"], dtype=object), _a("1", "component")),
        },
    )


DIPS = (58.0, 61.0, 63.0, 60.0)


@pytest.fixture(scope="module")
def scene4(scene):
    """The default scene with four realizations."""
    return scene.replace(**{"realizations.seeds": [11, 12, 13, 14]})


@pytest.fixture(scope="module")
def scene4_path(scene4, tmp_path_factory):
    path = tmp_path_factory.mktemp("scene") / "scene.yaml"
    path.write_text(scene4.to_yaml())
    return path


@pytest.fixture(scope="module")
def ensemble_files(tmp_path_factory, scene4):
    folder = tmp_path_factory.mktemp("ens")
    return [p for k, dip in enumerate(DIPS) for p in write_realization(folder, scene4, k, dip)]


@pytest.fixture(scope="module")
def ensemble_ds(ensemble_files, scene4):
    return ensemble.build_ensemble(scene4, ensemble.collect_inputs(reversed(ensemble_files)))


# ------------------------------------------------------------------------------------------
# Statistics against numpy
# ------------------------------------------------------------------------------------------


def _masked_sample(rng, n=7, shape=(3, 5, 6)):
    a = rng.normal(size=(n, *shape))
    a[rng.random(a.shape) < 0.3] = np.nan  # cells rock in some realizations and not others
    a[:, 0, 0, 0] = np.nan  # never rock
    a[1:, 0, 0, 1] = np.nan  # rock once: mean defined, std not
    a[:, 0, 0, 2] = 4.25  # constant
    return a


def test_nan_stats_match_numpy():
    rng = np.random.default_rng(1)
    a = _masked_sample(rng)
    q = (0.05, 0.25, 0.5, 0.95, 1.0, 0.0)
    st = ensemble.nan_stats(a, q)
    count = np.isfinite(a).sum(0)
    np.testing.assert_array_equal(st["count"], count)
    with np.errstate(invalid="ignore"), pytest.warns(RuntimeWarning):
        ref_mean = np.nanmean(a, axis=0)
    np.testing.assert_allclose(st["mean"], ref_mean, rtol=1e-14, equal_nan=True)
    with pytest.warns(RuntimeWarning):
        ref_std = np.nanstd(a, axis=0, ddof=1)
    ref_std[count < 2] = np.nan
    np.testing.assert_allclose(st["std"], ref_std, rtol=1e-13, equal_nan=True)
    np.testing.assert_allclose(st["sem"], ref_std / np.sqrt(count), rtol=1e-13, equal_nan=True)
    with pytest.warns(RuntimeWarning):
        ref_q = np.nanquantile(a, q, axis=0)
    np.testing.assert_array_equal(st["quantile"], ref_q)  # bit for bit
    assert np.isnan(st["mean"][0, 0, 0]) and st["count"][0, 0, 0] == 0
    assert np.isfinite(st["mean"][0, 0, 1]) and np.isnan(st["std"][0, 0, 1])
    assert st["std"][0, 0, 2] == 0.0


def test_running_sem_matches_brute_force():
    rng = np.random.default_rng(2)
    a = _masked_sample(rng, n=9) * 1e3 + 5e6  # large offset: shifted Welford stays accurate
    out = ensemble.running_sem(a)
    for n in range(1, a.shape[0] + 1):
        sub = a[:n]
        cnt = np.isfinite(sub).sum(0)
        with np.errstate(invalid="ignore", divide="ignore"), pytest.warns(RuntimeWarning):
            ref = np.nanstd(sub, axis=0, ddof=1) / np.sqrt(cnt)
        ref[cnt < 2] = np.nan
        np.testing.assert_allclose(out[n - 1], ref, rtol=1e-9, equal_nan=True)


# ------------------------------------------------------------------------------------------
# Streaming statistics (bounded memory) against numpy on the stacked arrays
# ------------------------------------------------------------------------------------------

#: Mean and std of the streamed Welford moments against numpy's two-pass nanmean / nanstd:
#: relative 1e-12, absolute 1e-12 of the largest magnitude (a mean near zero).
STREAM_RTOL = 1e-12


def _reference_moments(a):
    count = np.isfinite(a).sum(0)
    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(a, axis=0)
        std = np.nanstd(a, axis=0, ddof=1)
    std[count < 2] = np.nan
    return count, mean, std


@pytest.mark.parametrize("n", [1, 2, 9])
def test_moments_match_numpy(n):
    rng = np.random.default_rng(10 + n)
    a = _masked_sample(rng, n=n) * 1e3 + 5e6  # large offset: Welford stays accurate
    moments = streaming.Moments(a.shape[1:])
    for row in a:
        moments.add(row)
    count, mean, std = _reference_moments(a)
    atol = STREAM_RTOL * np.nanmax(np.abs(a))
    np.testing.assert_array_equal(moments.count, count)
    np.testing.assert_allclose(moments.mean_or_nan(), mean, rtol=STREAM_RTOL, atol=atol, equal_nan=True)
    # std of values of size 1e3 on an offset of 5e6: cancellation bounds it at ~1e-16 * 5e6
    np.testing.assert_allclose(moments.std(1), std, rtol=1e-9, equal_nan=True)
    np.testing.assert_allclose(moments.sem(), std / np.sqrt(count), rtol=1e-9, equal_nan=True)
    if n >= 2:  # Chan's combination of two disjoint parts equals the whole
        half = n // 2
        left, right = streaming.Moments(a.shape[1:]), streaming.Moments(a.shape[1:])
        for row in a[:half]:
            left.add(row)
        for row in a[half:]:
            right.add(row)
        left.merge(right)
        np.testing.assert_array_equal(left.count, count)
        np.testing.assert_allclose(left.mean_or_nan(), mean, rtol=STREAM_RTOL, atol=atol, equal_nan=True)
        np.testing.assert_allclose(left.std(1), std, rtol=1e-9, equal_nan=True)


def test_moments_unit_scale_to_1e12():
    rng = np.random.default_rng(5)
    a = _masked_sample(rng, n=40)
    moments = streaming.Moments(a.shape[1:])
    for row in a:
        moments.add(row)
    _, mean, std = _reference_moments(a)
    np.testing.assert_allclose(moments.mean_or_nan(), mean, rtol=STREAM_RTOL, atol=STREAM_RTOL * 5, equal_nan=True)
    np.testing.assert_allclose(moments.std(1), std, rtol=STREAM_RTOL, equal_nan=True)


@pytest.mark.parametrize("n", [1, 2, 9])
def test_chunked_quantiles_are_exact_for_any_budget(n, tmp_path):
    rng = np.random.default_rng(20 + n)
    a = _masked_sample(rng, n=n)
    q = (0.0, 0.05, 0.5, 0.95, 1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ref = np.nanquantile(a, q, axis=0).reshape(len(q), -1)
    with streaming.RowSpill(a[0].size, tmp_path) as spill:
        for row in a:
            spill.append(row)
        assert spill.nbytes == a.nbytes
        np.testing.assert_array_equal(np.array(list(spill.iter_rows())), a.reshape(n, -1))
        for budget in (1, 8 * n * 2 * 7, 10**9):  # one column per chunk, 7 columns, everything
            np.testing.assert_array_equal(streaming.chunked_nan_quantile(spill, q, budget), ref)


def test_chunked_gram_matches_product(tmp_path):
    rng = np.random.default_rng(6)
    a = rng.normal(size=(6, 50))
    with streaming.RowSpill(50, tmp_path) as spill:
        for row in a:
            spill.append(row)
        for budget in (1, 8 * 6 * 13, 10**9):
            g = streaming.chunked_gram(spill, 10, 40, budget)
            np.testing.assert_allclose(g, a[:, 10:40] @ a[:, 10:40].T, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("tile", [1, 7, 50, 64])
def test_tiled_spill_reads_back_what_was_written(tile, tmp_path):
    """Column tiles (one read per tile) give the same rows, column blocks, quantiles and Gram as row-major."""
    rng = np.random.default_rng(40 + tile)
    a = rng.normal(size=(9, 50))
    a[2, 5] = np.nan
    q = (0.0, 0.25, 0.5, 1.0)
    with streaming.RowSpill(50, tmp_path, capacity=9, tile_width=tile) as spill:
        for row in a:
            spill.append(row)
        with pytest.raises(ValueError, match="capacity 9"):
            spill.append(a[0])
        np.testing.assert_array_equal(np.array(list(spill.iter_rows(budget_bytes=8 * 50 * 2))), a)
        for start, stop, rows in ((0, 50, None), (3, 11, None), (13, 14, (2, 5)), (0, 7, (8, 9))):
            got = spill.columns(start, stop, rows)
            r0, r1 = rows or (0, 9)
            np.testing.assert_array_equal(got, a[r0:r1, start:stop])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ref = np.nanquantile(a, q, axis=0)
        for budget in (1, 8 * 9 * 2 * 7, 10**9):
            np.testing.assert_array_equal(streaming.chunked_nan_quantile(spill, q, budget), ref)
            g = streaming.chunked_gram(spill, 10, 40, budget, rows=(1, 4))
            np.testing.assert_allclose(g, a[1:4, 10:40] @ a[:, 10:40].T, rtol=1e-13, atol=1e-13)


def test_tiled_spill_needs_its_capacity(tmp_path):
    with pytest.raises(ValueError, match="capacity"):
        streaming.RowSpill(50, tmp_path, tile_width=7)


def _build(files, scene, n, **kw):
    chosen = [p for p in files if int(p.parent.name[1:]) < n]
    return ensemble.build_ensemble(scene, ensemble.collect_inputs(chosen), **kw)


@pytest.mark.parametrize("n", [1, 2])
def test_few_realizations_match_numpy(ensemble_files, scene4, n):
    """One and two realizations: statistics from the stacked files with numpy."""
    ds = _build(ensemble_files, scene4, n)
    chosen = [p for p in ensemble_files if int(p.parent.name[1:]) < n]
    eps = np.stack([xr.open_dataset(p)["volumetric_strain"].values for p in chosen if p.name == "strain.nc"])
    count, mean, std = _reference_moments(eps)
    np.testing.assert_array_equal(ds["volumetric_strain_count"].values, count)
    np.testing.assert_allclose(ds["volumetric_strain_mean"].values, mean, rtol=STREAM_RTOL, atol=1e-14, equal_nan=True)
    np.testing.assert_allclose(ds["volumetric_strain_std"].values, std, rtol=STREAM_RTOL, atol=1e-15, equal_nan=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ref_q = np.nanquantile(eps, scene4.ensemble.quantiles, axis=0)
    np.testing.assert_array_equal(ds["volumetric_strain_quantile"].values, ref_q)
    traces = np.stack([xr.open_dataset(p)["traces"].values for p in chosen if p.name == "shots.nc"])
    np.testing.assert_allclose(ds["traces_mean"].values, traces.mean(0), rtol=STREAM_RTOL, atol=1e-14)
    if n == 1:
        assert np.isnan(ds["traces_std"].values).all() and np.isnan(ds["volumetric_strain_std"].values).all()
        np.testing.assert_allclose(ds["gather_correlation"].values, 1.0, rtol=1e-13)
    else:
        np.testing.assert_allclose(ds["traces_std"].values, traces.std(0, ddof=1), rtol=1e-10, atol=1e-14)
        g = traces - traces.mean(axis=(-2, -1), keepdims=True)
        for s in range(traces.shape[1]):
            ref = np.corrcoef(g[:, s, 0].reshape(n, -1))
            np.testing.assert_allclose(ds["gather_correlation"].values[:, :, s, 0], ref, rtol=1e-12)


def test_chunk_budget_does_not_change_results(ensemble_ds, ensemble_files, scene4, tmp_path):
    """Chunks of 499 columns (dozens per field) give the default budget's one-chunk dataset (quantiles bit for bit)."""
    budget = 8 * 4 * 2 * 499  # 4 realizations, a block and its sorted copy: 499 columns
    small = ensemble.build_ensemble(
        scene4, ensemble.collect_inputs(ensemble_files), budget_bytes=budget, scratch=tmp_path
    )
    assert set(small.data_vars) == set(ensemble_ds.data_vars)
    for name, var in ensemble_ds.data_vars.items():
        if name == "gather_correlation":  # sums over chunks in another order
            np.testing.assert_allclose(small[name].values, var.values, rtol=1e-13, atol=1e-14)
        else:
            np.testing.assert_array_equal(small[name].values, var.values, err_msg=name)
    assert not list(tmp_path.iterdir())  # the spill files are gone


def test_sem_decay_matches_in_memory_reference(ensemble_ds, ensemble_files):
    """The replayed SEM decay equals the cell mean of running_sem on the stacked fields."""
    models = [xr.open_dataset(p).load() for p in sorted(ensemble_files) if p.name == "model.nc"]
    vp = np.stack([np.where(m["rock_mask"].values == 1, m["vp"].values, np.nan) for m in models])
    sem_n = ensemble.running_sem(vp)
    np.testing.assert_allclose(
        ensemble_ds["vp_sem_domain_mean"].values, ensemble._cell_mean(sem_n), rtol=1e-9, equal_nan=True
    )
    zone = ensemble_ds["fault_zone_probability"].values > 0
    np.testing.assert_allclose(
        ensemble_ds["vp_sem_fault_zone_mean"].values, ensemble._cell_mean(sem_n, zone[None]), rtol=1e-9, equal_nan=True
    )


def test_trace_statistics_match_numpy():
    rng = np.random.default_rng(3)
    t = rng.normal(size=(5, 2, 1, 4, 50))
    st = ensemble.trace_statistics(t)
    np.testing.assert_allclose(st["mean"], t.mean(0))
    np.testing.assert_allclose(st["std"], t.std(0, ddof=1))
    np.testing.assert_allclose(st["rms"], np.sqrt((t**2).mean(-1)))
    for s in range(2):
        for r in range(4):
            c = np.corrcoef(t[:, s, 0, r, :])
            np.testing.assert_allclose(st["correlation_mean"][s, 0, r], c[np.triu_indices(5, 1)].mean(), rtol=1e-12)
        g = np.corrcoef(t[:, s, 0].reshape(5, -1))
        np.testing.assert_allclose(st["gather_correlation"][:, :, s, 0], g, rtol=1e-12, atol=1e-14)


def test_gathers_with_different_time_steps_are_resampled():
    """Realizations modelled with different dt (max velocity differs) share one time axis."""
    f0 = 25.0

    def ricker(t, t0):
        arg = (np.pi * f0 * (t - t0)) ** 2
        return (1 - 2 * arg) * np.exp(-arg)

    t1 = np.arange(0, 0.25 + 1e-12, 1.17e-4)
    t2 = np.arange(0, 0.2501, 1.32e-4)
    g1 = ricker(t1, 0.08)[None, None, None, :] * np.ones((2, 1, 3, 1))
    g2 = ricker(t2, 0.09)[None, None, None, :] * np.ones((2, 1, 3, 1))
    time, traces, resampled = ensemble.common_time_axis([(Path("a"), t1, g1), (Path("b"), t2, g2)])
    assert resampled and np.allclose(np.diff(time), 1.32e-4) and time[-1] <= 0.25
    np.testing.assert_allclose(traces[0, 0, 0, 0], ricker(time, 0.08), atol=1e-4)
    np.testing.assert_allclose(traces[1, 1, 0, 2], ricker(time, 0.09), atol=1e-12)
    same = ensemble.common_time_axis([(Path("a"), t1, g1), (Path("c"), t1, 2 * g1)])
    assert not same[2] and same[1].shape == (2, *g1.shape)
    with pytest.raises(ensemble.InputError, match="shape"):
        ensemble.common_time_axis([(Path("a"), t1, g1), (Path("d"), t2, g2[:, :, :2])])


def test_ensemble_fields_match_numpy_on_files(ensemble_ds, ensemble_files, scene4):
    ds = ensemble_ds
    assert list(ds["realization"].values) == [0, 1, 2, 3]
    strains = [xr.open_dataset(p).load() for p in ensemble_files if p.name == "strain.nc"]
    models = [xr.open_dataset(p).load() for p in ensemble_files if p.name == "model.nc"]
    eps = np.stack([s["volumetric_strain"].values for s in strains])
    rock = np.stack([s["rock_mask"].values for s in strains]) == 1
    partial = (rock.sum(0) > 0) & (rock.sum(0) < len(strains))
    assert partial.sum() > 100  # the test covers cells rock in some realizations only
    with np.errstate(invalid="ignore"), pytest.warns(RuntimeWarning):
        np.testing.assert_allclose(ds["volumetric_strain_mean"].values, np.nanmean(eps, 0), equal_nan=True)
        ref_std = np.nanstd(eps, 0, ddof=1)
    ref_std[np.isfinite(eps).sum(0) < 2] = np.nan
    np.testing.assert_allclose(ds["volumetric_strain_std"].values, ref_std, rtol=1e-12, equal_nan=True)
    np.testing.assert_array_equal(ds["volumetric_strain_count"].values, np.isfinite(eps).sum(0))
    # model fields: the air fill above the surface (vp = 0) is excluded where rock_mask is 0
    vp = np.stack([np.where(m["rock_mask"].values == 1, m["vp"].values, np.nan) for m in models])
    with pytest.warns(RuntimeWarning):
        ref_q = np.nanquantile(vp, scene4.ensemble.quantiles, axis=0)
    np.testing.assert_allclose(ds["vp_quantile"].values, ref_q, rtol=1e-14, equal_nan=True)
    assert np.nanmin(ds["vp_mean"].values) > 1000.0
    np.testing.assert_allclose(ds["rock_probability"].values, rock.mean(0))
    shear = np.stack([s["max_shear_strain"].values for s in strains])
    with np.errstate(invalid="ignore"):
        zone = rock & ((shear > 0.05) | (np.abs(eps) > 0.02))
    np.testing.assert_allclose(ds["fault_zone_probability"].values, zone.mean(0))
    # SEM decay: at n = N it is the cell mean of the per-cell SEM
    np.testing.assert_allclose(
        ds["vp_sem_domain_mean"].isel(n_realizations=-1).values,
        np.nanmean(ds["vp_sem"].values, axis=(1, 2)),
        rtol=1e-10,
    )
    assert np.isnan(ds["vp_sem_domain_mean"].isel(n_realizations=0).values).all()
    # trace statistics
    traces = np.stack([xr.open_dataset(p)["traces"].values for p in ensemble_files if p.name == "shots.nc"])
    np.testing.assert_allclose(ds["traces_mean"].values, traces.mean(0))
    np.testing.assert_allclose(ds["rms_amplitude"].values, np.sqrt((traces**2).mean(-1)))
    # metric distributions
    dips = ds["fault_dip"].values
    np.testing.assert_allclose(ds["fault_dip_mean"].values, dips.mean(0))
    np.testing.assert_allclose(ds["fault_dip_std"].values, dips.std(0, ddof=1))
    np.testing.assert_allclose(ds["broken_bonds"].values[:, -1], 60 + np.arange(4))
    np.testing.assert_allclose(ds["broken_bond_fraction"].values[:, 0], (15 + np.arange(4)) / 1000)


def test_ensemble_metrics_recover_synthetic_truth(ensemble_ds, scene4):
    ds = ensemble_ds
    h = scene4.grid.spacing
    # dip of each realization's band (small 240 x 60 m grid): within 1.5 degrees
    np.testing.assert_allclose(ds["fault_dip"].values, np.array(DIPS)[:, None] + 0 * ds["throw"].values, atol=1.5)
    # throw on the marker bands: within one grid spacing
    np.testing.assert_allclose(ds["fault_throw"].values, np.broadcast_to(ds["throw"].values, (4, 4)), atol=h)
    np.testing.assert_allclose(ds["surface_throw"].values, np.broadcast_to(ds["throw"].values, (4, 4)), atol=1e-9)
    # width of a Gaussian band of amplitude A above the threshold: 2 sigma sqrt(2 ln(A / thr))
    amp = 0.1 + 0.03 * ds["throw"].values
    thr = scene4.ensemble.threshold_max_shear_strain
    expected = 2 * BAND_SIGMA * np.sqrt(2 * np.log(amp / (thr - 0.005)))  # noise U(0, 0.01): mean 0.005
    np.testing.assert_allclose(ds["fault_zone_width"].values, np.broadcast_to(expected, (4, 4)), atol=0.5 * h)


def test_ensemble_attributes_are_cf(ensemble_ds):
    for name, var in list(ensemble_ds.data_vars.items()) + list(ensemble_ds.coords.items()):
        assert "units" in var.attrs and "long_name" in var.attrs, name
    for name in (
        "vp_mean",
        "vp_std",
        "fault_zone_probability",
        "traces_std",
        "volumetric_strain_count",
        "fault_dip_mean",
        "rms_amplitude",
    ):
        assert "cell_methods" in ensemble_ds[name].attrs, name
    assert ensemble_ds["vp_mean"].attrs["cell_methods"].startswith("realization: mean")
    # CF 7.3: each name is a dimension of the variable or a standard name (realization, time),
    # each method one of CF Appendix E; quantiles have no CF method, so they carry none
    cf_methods = {"point", "sum", "mean", "maximum", "minimum", "mid_range", "standard_deviation", "variance"}
    cf_methods |= {"mode", "median", "sum_of_squares", "root_mean_square"}
    for name, var in ensemble_ds.data_vars.items():
        text = re.sub(r"\([^)]*\)", "", var.attrs.get("cell_methods", ""))
        for names, method in re.findall(r"((?:\w+:\s*)+)(\w+)", text):
            assert method in cf_methods, (name, method)
            for dim in re.findall(r"(\w+):", names):
                assert dim in var.dims or dim in ("realization", "time"), (name, dim)
        assert "comment:" not in var.attrs.get("cell_methods", ""), name
    assert "cell_methods" not in ensemble_ds["vp_quantile"].attrs


# ------------------------------------------------------------------------------------------
# Fault metrics on synthetic fields with known geometry
# ------------------------------------------------------------------------------------------


def _band_field(dip, side, *, h=2.0, width=600.0, height=150.0, sigma=4.0, amplitude=0.3, seed=0, distractors=True):
    rng = np.random.default_rng(seed)
    x = np.arange(h / 2, width, h)
    z = np.arange(h / 2, height, h)
    zz, xx = np.meshgrid(z, x, indexing="ij")
    x0 = width / 2 + side * 0.5 * height / math.tan(math.radians(dip))
    g, _ = gaussian_band(xx, zz, x0, dip, side, sigma, amplitude)
    if distractors:
        g = g + rng.uniform(0, 0.02, zz.shape)
        # an antithetic band (dipping the other way) in the upper part and random blobs
        t2 = math.radians(65)
        d2 = -(xx - (x0 + side * 50)) * math.sin(t2) + side * zz * math.cos(t2)
        g += 0.15 * np.exp(-(d2**2) / (2 * 3.0**2)) * (zz > 0.5 * height)
        for _ in range(6):
            cx, cz = rng.uniform(0, width), rng.uniform(0, height)
            g += 0.2 * np.exp(-((xx - cx) ** 2 + (zz - cz) ** 2) / (2 * 5.0**2))
    g[zz > height - 8] = np.nan  # above the free surface
    return x, z, g


@pytest.mark.parametrize("dip_direction", ["right", "left"])
@pytest.mark.parametrize("dip", [30.0, 45.0, 60.0, 75.0])
def test_dip_of_synthetic_band(dip, dip_direction):
    """Tolerance: 0.75 degree (h = 2 m, band 150 m high, noise, antithetic band, blobs)."""
    side = 1.0 if dip_direction == "right" else -1.0
    x, z, g = _band_field(dip, side, seed=int(dip))
    fit = metrics.fit_fault_band(x, z, g, 0.05, dip_direction)
    assert fit.ok
    assert abs(fit.dip - dip) < 0.75
    assert abs(fit.dip_lower - dip) < 1.5 and abs(fit.dip_upper - dip) < 1.5


def test_dip_sees_a_flatter_fault():
    """A flatter (listric-like) upper segment shows in dip_upper < dip_lower."""
    h = 2.0
    x = np.arange(h / 2, 600, h)
    z = np.arange(h / 2, 150, h)
    zz, xx = np.meshgrid(z, x, indexing="ij")
    lower, _ = gaussian_band(xx, zz, 300.0, 70.0, 1.0, 3.0, 0.3)
    x_knee = 300.0 - 75.0 / math.tan(math.radians(70.0))
    upper, _ = gaussian_band(xx, zz - 75.0, x_knee, 50.0, 1.0, 3.0, 0.3)
    g = np.where(zz < 75.0, lower, upper)
    fit = metrics.fit_fault_band(x, z, g, 0.05, "right")
    assert fit.dip_upper < fit.dip_lower - 10
    assert 50 < fit.dip < 70


def test_no_band_gives_nan():
    x = np.arange(1.0, 100.0, 2.0)
    z = np.arange(1.0, 50.0, 2.0)
    g = np.full((z.size, x.size), 0.01)
    fit = metrics.fit_fault_band(x, z, g, 0.05)
    assert not fit.ok and math.isnan(metrics.band_width(x, z, g, 0.05, fit)[0])


def test_scattered_strain_or_a_short_band_is_no_fault():
    """Blobs of high strain (no localised band) and a band in the lowest 20 % are refused.

    Eight random blobs in a 240 x 60 m field: at most 2 of 20 fields give a "fault" (three or
    more blobs that happen to line up pass the gates; 3 of 100 in a longer trial).
    """
    h = 2.0
    x = np.arange(h / 2, 240, h)
    z = np.arange(h / 2, 60, h)
    zz, xx = np.meshgrid(z, x, indexing="ij")
    accepted = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        g = rng.uniform(0, 0.02, zz.shape)
        for _ in range(8):
            cx, cz = rng.uniform(0, 240), rng.uniform(0, 60)
            g += 0.2 * np.exp(-((xx - cx) ** 2 + (zz - cz) ** 2) / (2 * 2.5**2))
        fit = metrics.fit_fault_band(x, z, g, 0.05, "right")
        assert fit.ok or fit.flag in (metrics.FLAG_SHORT, metrics.FLAG_GAPPY)
        accepted += fit.ok
    assert accepted <= 2
    band, _ = gaussian_band(xx, zz, 120.0, 60.0, 1.0, 2.0, 0.3)
    fit = metrics.fit_fault_band(x, z, np.where(zz < 12, band, 0.0), 0.05, "right")
    assert not fit.ok and fit.flag == metrics.FLAG_SHORT
    fit = metrics.fit_fault_band(x, z, band, 0.05, "right")
    assert fit.ok and fit.flag == metrics.FLAG_OK


@pytest.mark.parametrize("dip", [45.0, 60.0])
def test_width_of_synthetic_bands(dip):
    """Gaussian band: within 0.3 h of 2 sigma sqrt(2 ln(A/thr)); top-hat band: within h."""
    h = 2.0
    x, z, g = _band_field(dip, 1.0, sigma=5.0, amplitude=0.3, distractors=False)
    fit = metrics.fit_fault_band(x, z, g, 0.05, "right")
    width, profile = metrics.band_width(x, z, g, 0.05, fit)
    expected = 2 * 5.0 * math.sqrt(2 * math.log(0.3 / 0.05))
    assert abs(width - expected) < 0.3 * h
    assert np.isfinite(profile).sum() > 0.8 * z.size * (142 / 150)
    # top-hat band of perpendicular width 20 m
    zz, xx = np.meshgrid(z, x, indexing="ij")
    _, dist = gaussian_band(xx, zz, 250.0, dip, 1.0, 1.0, 1.0)
    top = np.where(np.abs(dist) <= 10.0, 0.2, 0.0)
    fit = metrics.fit_fault_band(x, z, top, 0.05, "right")
    width, _ = metrics.band_width(x, z, top, 0.05, fit)
    assert abs(fit.dip - dip) < 0.5
    assert abs(width - 20.0) <= h


@pytest.mark.parametrize("throw", [7.0, 15.0, 33.0])
def test_throw_on_synthetic_markers(throw):
    """Throw from offset marker bands (bottom-up or top-down numbering) within one cell h."""
    h = 2.0
    x = np.arange(h / 2, 600, h)
    z = np.arange(h / 2, 200, h)
    zz, xx = np.meshgrid(z, x, indexing="ij")
    _, dist = gaussian_band(xx, zz, 250.0, 60.0, 1.0, 1.0, 1.0)
    hanging = dist < 0
    z0 = np.where(hanging, zz + throw, zz)
    # drag near the fault: markers bent within 20 m, not measured
    z0 = z0 + np.where(np.abs(dist) < 20, 3.0 * np.sign(dist), 0.0)
    marker = np.floor(z0 / 12.5).astype(int)
    marker[zz > np.where(hanging, 190 - throw, 190)] = -1
    g, _ = gaussian_band(xx, zz, 250.0, 60.0, 1.0, 4.0, 0.3)
    fit = metrics.fit_fault_band(x, z, g, 0.05, "right")
    for m in (marker, np.where(marker >= 0, 100 - marker, -1)):
        value, per = metrics.marker_throw(x, z, m, fit, "right", near=30.0, far=200.0)
        assert abs(value - throw) <= h
        assert len(per) >= 10
    surface = np.where(hanging[0], 190 - throw, 190.0)
    assert metrics.surface_throw(x, surface, fit, "right", near=30.0, far=200.0) == pytest.approx(throw)


# ------------------------------------------------------------------------------------------
# Inputs and CLI
# ------------------------------------------------------------------------------------------


def test_collect_groups_by_attributes_not_names(tmp_path, scene):
    paths = write_realization(tmp_path, scene, 1, 60.0, shots=False) + write_realization(
        tmp_path, scene, 0, 60.0, shots=False
    )
    renamed = []
    for i, p in enumerate(paths):  # names say nothing
        q = tmp_path / f"file{i}.nc"
        p.rename(q)
        renamed.append(q)
    packing = write_dataset(
        xr.Dataset({"x": ("particle", np.zeros(3), _a("m", "x"))}),
        tmp_path / "packing.nc",
        stage="pack",
        scene=scene,
        realization=0,
    )
    groups = ensemble.collect_inputs([*renamed, packing])  # packing.nc is skipped
    assert [g.index for g in groups] == [0, 1]
    assert set(groups[0].files) == {"strain", "model", "dem"}
    assert groups[1].seed == scene.seed_of(1)


def test_realization_from_folder_when_attribute_missing(tmp_path, scene, caplog):
    """Files without a 'realization' attribute are grouped by their r<k> folder, with a warning."""
    paths = write_realization(tmp_path, scene, 1, 60.0, shots=False, dem=False)
    for p in paths:
        with xr.open_dataset(p) as handle:
            ds = handle.load()
        del ds.attrs["realization"], ds.attrs["seed"]
        ds.to_netcdf(p.with_suffix(".tmp"))
        p.with_suffix(".tmp").replace(p)
    groups = ensemble.collect_inputs(paths)
    assert [g.index for g in groups] == [1] and groups[0].seed is None
    assert "folder name" in caplog.text
    moved = tmp_path / "elsewhere.nc"
    paths[0].rename(moved)
    with pytest.raises(ensemble.InputError, match="'realization' is missing"):
        ensemble.collect_inputs([moved])


def test_cli_writes_ensemble(tmp_path, scene4_path, ensemble_files):
    out = tmp_path / "ensemble.nc"
    rc = ensemble.main(["--scene", str(scene4_path), "--out", str(out), *map(str, ensemble_files)])
    assert rc == 0
    ds = xr.open_dataset(out)
    assert ds.attrs["stage"] == "ensemble" and ds.attrs["n_realizations"] == 4
    assert ds.attrs["inputs"].count("sha256:") == len(ensemble_files)
    assert ds["vp_quantile"].sizes["quantile"] == 3


def _bad_cases(tmp_path, scene, files):
    strain0 = files[0]
    other = scene.replace(name="other")
    alien = write_realization(tmp_path / "alien", other, 3, 60.0, shots=False, dem=False)
    wrong_units = xr.open_dataset(strain0).load()
    wrong_units["volumetric_strain"].attrs["units"] = "%"
    bad = write_dataset(wrong_units, tmp_path / "bad" / "strain.nc", stage="grid", scene=scene, realization=0)
    packing = write_dataset(
        xr.Dataset({"x": ("particle", np.zeros(3), _a("m", "x"))}),
        tmp_path / "study.nc",
        stage="study",
        scene=scene,
        realization=0,
    )
    model_only = [p for p in files if p.name == "model.nc"][:1]
    return {
        "missing": [str(tmp_path / "nope.nc")],
        "not netcdf": [str(tmp_path / "junk.nc")],
        "wrong stage": [str(strain0), str(packing)],
        "duplicate": [str(strain0), str(strain0)],
        "mixed scenes": [str(strain0), *map(str, alien)],
        "no strain": list(map(str, model_only)),
        "kind missing in one": [str(p) for p in files if not (p.name == "model.nc" and "r1" in str(p))],
        "wrong units": [str(bad), *[str(p) for p in files if p.name == "model.nc" and "r0" in str(p)]],
    }


def test_cli_bad_input_exit_2_one_line(tmp_path, scene4, scene4_path, ensemble_files, capsys):
    (tmp_path / "junk.nc").write_text("not a netcdf file")
    for case, args in _bad_cases(tmp_path, scene4, ensemble_files).items():
        out = tmp_path / "out" / "ensemble.nc"
        rc = ensemble.main(["--scene", str(scene4_path), "--out", str(out), *args])
        err = capsys.readouterr().err.strip()
        assert rc == 2, case
        assert len(err.splitlines()) == 1 and err.startswith("pipeline.ensemble: error:"), (case, err)
        assert not out.exists(), case


def test_cli_refuses_other_scene(tmp_path, ensemble_files, capsys, scene4):
    path = tmp_path / "s.yaml"
    path.write_text(scene4.replace(name="someother").to_yaml())
    rc = ensemble.main(["--scene", str(path), "--out", str(tmp_path / "e.nc"), *map(str, ensemble_files)])
    assert rc == 2 and "someother" in capsys.readouterr().err


def test_real_grid_and_rockphys_outputs(tmp_path, scene):
    """Through the real grid and rockphys stages: a kinematic fault of known dip and throw.

    The hanging wall of a jittered hexagonal packing slides rigidly down a plane of dip 56 or
    64 degrees through the basement fault tip (pipeline.strain.fault_displacement); the fitted
    dip is within 1 degree, the marker and surface throws within one cell of the imposed one.
    """
    from pipeline import grid as gm
    from pipeline import rockphys
    from pipeline import strain as sk

    scene_path = tmp_path / "scene.yaml"
    scene_path.write_text(scene.to_yaml())
    throws = np.array([0.0, *scene.snapshots.throws])
    files = []
    for k, dip in enumerate((56.0, 64.0)):
        x, z, r = sk.hexagonal_packing(scene.domain.width, scene.domain.height, 2.0, 0.8, 1.0, seed=k)
        moves = [sk.fault_displacement(x, z, scene.fault.x0, dip, t) for t in throws[1:]]
        xs, zs = np.array([x, *[m[0] for m in moves]]), np.array([z, *[m[1] for m in moves]])
        dem = gm.dem_dataset(throws, xs, zs, r, np.zeros(x.size, np.int32))
        d = tmp_path / f"r{k}"
        write_dataset(dem, d / "dem.nc", stage="fault", scene=scene, realization=k)
        assert gm.main(["--scene", str(scene_path), "--input", str(d / "dem.nc"), "--out", str(d / "strain.nc")]) == 0
        assert (
            rockphys.main(["--scene", str(scene_path), "--input", str(d / "strain.nc"), "--out", str(d / "model.nc")])
            == 0
        )
        files += [d / "strain.nc", d / "model.nc"]
    out = tmp_path / "ensemble.nc"
    assert ensemble.main(["--scene", str(scene_path), "--out", str(out), *map(str, files)]) == 0
    ds = xr.open_dataset(out)
    moved = ds["throw"].values > 0
    assert np.isnan(ds["fault_dip"].values[:, ~moved]).all()  # throw 0: no band
    np.testing.assert_allclose(ds["fault_dip"].values[:, moved], np.array([[56.0] * 4, [64.0] * 4]), atol=1.0)
    h = scene.grid.spacing
    np.testing.assert_allclose(ds["fault_throw"].values[:, moved], np.broadcast_to(throws[moved], (2, 4)), atol=h)
    np.testing.assert_allclose(ds["surface_throw"].values[:, moved], np.broadcast_to(throws[moved], (2, 4)), atol=h / 2)
    assert np.nanmin(ds["vp_mean"].values) > 1000.0  # no air fill in the rock statistics


def test_cantilever_gets_no_dip(tmp_path, scene):
    """A dem.nc whose hanging wall stays up: dip NaN, flag 4, counted; a following one keeps it."""
    from pipeline import metrics as fm
    from pipeline.ensemble import build_ensemble, collect_inputs
    from pipeline.io import write_dataset as wd

    rng = np.random.default_rng(2)
    x0, z0 = rng.uniform(0, 240, 400), rng.uniform(0, 60, 400)
    throws = np.array([0.0, 6.0, 12.0])
    g = grid.GridSpec.from_scene(scene)
    xx, zz = np.meshgrid(g.x, g.z)
    band = 0.4 * np.exp(-0.5 * (((xx - 90.0) * np.sin(1.2) + zz * np.cos(1.2)) / 4.0) ** 2)
    paths = []
    for k, follow in enumerate((1.0, 0.4)):
        z = np.stack([z0 - follow * t * (x0 > 90.0) for t in throws])
        x = np.stack([x0] * 3)
        folder = tmp_path / f"r{k}"
        dem = grid.dem_dataset(throws, x, z, np.full(400, 1.0), np.zeros(400, np.int64))
        dem["broken_bonds_total"] = (("throw",), np.array([0, 5, 9]), {"units": "1", "long_name": "broken"})
        paths.append(wd(dem, folder / "dem.nc", stage="fault", scene=scene, realization=k))
        fields = {
            "volumetric_strain": np.stack([band * 0.1] * 3),
            "max_shear_strain": np.stack([band] * 3),
            "solid_fraction": np.ones((3, g.nz, g.nx)),
            "material": np.zeros((3, g.nz, g.nx), np.int32),
            "marker_layer": np.broadcast_to((zz // 6).astype(np.int32), (3, g.nz, g.nx)).copy(),
            "rock_mask": np.ones((3, g.nz, g.nx), np.int8),
        }
        st = grid.build_strain_dataset(
            fields, np.full((3, g.nx), 60.0), np.zeros(3, int), np.zeros(3, int), throws, g, scene, grid.StrainOptions()
        )
        paths.append(wd(st, folder / "strain.nc", stage="grid", scene=scene, realization=k))
    ens = build_ensemble(scene, collect_inputs(paths))
    dips = ens["fault_dip"].values[:, -1]
    assert np.isfinite(dips[0]) and np.isnan(dips[1])
    assert ens["fault_fit_flag"].values[1, -1] == fm.FLAG_HANGING
    assert ens["fault_not_found_count"].values[-1] == 1
    assert ens["hanging_wall_subsidence"].values[:, -1] == pytest.approx([1.0, 0.4])
