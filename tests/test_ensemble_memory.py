"""Bounded memory of the ensemble and report stages: block-written gather correlations, capped galleries.

The streamed results are compared with in-memory references (numpy on the stacked files, and
the all-at-once :func:`pipeline.ensemble.build_ensemble`) to stated tolerances.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import xarray as xr

from pipeline import ensemble, io, report
from pipeline.report.build import build_report, read_ensemble
from tests.test_ensemble import write_realization

#: Tolerance of gather correlations summed over other chunks or blocks of rows (rounding only).
GRAM_RTOL = 1e-12


@pytest.fixture(scope="module")
def four(tmp_path_factory, scene):
    """Four realizations with shots and dem files, and their scene file."""
    folder = tmp_path_factory.mktemp("mem")
    scene4 = scene.replace(**{"realizations.seeds": [3, 4, 5, 6]})
    scene_path = folder / "scene.yaml"
    scene_path.write_text(scene4.to_yaml())
    files = [p for k, dip in enumerate((55.0, 58.0, 61.0, 64.0)) for p in write_realization(folder, scene4, k, dip)]
    return scene4, scene_path, files, folder


@pytest.fixture(scope="module")
def written(four):
    """ensemble.nc written by the stage with a budget of one realization's row per block (four blocks)."""
    _, scene_path, files, folder = four
    out = folder / "ensemble.nc"
    budget_mib = 2 * 8 * 4 * 2 / 2**20  # half the budget: one row of 4 realizations x 2 shots
    argv = ["--scene", str(scene_path), "--out", str(out), "--memory-budget", str(budget_mib), *map(str, files)]
    assert ensemble.main(argv) == 0
    return out


def test_row_blocks_cover_once():
    from pipeline.streaming import row_blocks

    for n, row, budget in ((10, 8, 80), (10, 8, 7), (1, 100, 10**6), (7, 3, 10)):
        blocks = list(row_blocks(n, row, budget))
        assert blocks[0][0] == 0 and blocks[-1][1] == n
        assert all(a[1] == b[0] for a, b in zip(blocks, blocks[1:], strict=False))
        assert all((r1 - r0) * row <= max(budget, row) for r0, r1 in blocks)


def test_block_written_gather_correlation_matches_numpy_and_memory(four, written):
    """Four blocks of one row each: the file equals np.corrcoef of the gathers and the in-memory dataset."""
    scene4, _, files, _ = four
    on_file = xr.open_dataset(written).load()
    traces = np.stack([xr.open_dataset(p)["traces"].values for p in files if p.name == "shots.nc"])
    g = traces - traces.mean(axis=(-2, -1), keepdims=True)
    corr = on_file["gather_correlation"].values
    assert corr.shape == (4, 4, traces.shape[1], traces.shape[2])
    assert "_FillValue" not in on_file["gather_correlation"].encoding or np.isnan(
        on_file["gather_correlation"].encoding["_FillValue"]
    )
    for s in range(traces.shape[1]):
        ref = np.corrcoef(g[:, s, 0].reshape(4, -1))
        np.testing.assert_allclose(corr[:, :, s, 0], ref, rtol=GRAM_RTOL, atol=1e-14)
        pairs = ref[np.triu_indices(4, 1)].mean()
        np.testing.assert_allclose(on_file["gather_correlation_mean"].values[s, 0], pairs, rtol=GRAM_RTOL)
    assert on_file["gather_correlation"].attrs["units"] == "1" and "long_name" in on_file["gather_correlation"].attrs
    memory = ensemble.build_ensemble(scene4, ensemble.collect_inputs(files))
    assert set(memory.data_vars) == set(on_file.data_vars)
    for name, var in memory.data_vars.items():
        if name == "gather_correlation":  # other chunks and blocks: rounding only
            np.testing.assert_allclose(on_file[name].values, var.values, rtol=GRAM_RTOL, atol=1e-14)
        elif var.dtype.kind == "O":
            assert list(on_file[name].values) == list(var.values), name
        else:
            np.testing.assert_array_equal(on_file[name].values, var.values, err_msg=name)


def test_block_variable_must_cover_its_rows_once(tmp_path):
    ds = xr.Dataset(coords={"a": ("a", np.arange(3), {"units": "1", "long_name": "a"})})
    attrs = {"units": "1", "long_name": "block variable"}

    def short():
        yield 0, np.ones((2, 2))

    def overlapping():
        yield 0, np.ones((2, 2))
        yield 1, np.ones((2, 2))

    ds = ds.assign_coords(b=("b", np.arange(2), {"units": "1", "long_name": "b"}))
    for blocks, match in ((short, "not written"), (overlapping, "overlaps")):
        with pytest.raises(ValueError, match=match):
            io.write_dataset(
                ds, tmp_path / "x.nc", stage="ensemble", blocks={"v": io.BlockVariable(("a", "b"), attrs, blocks)}
            )
        assert not list(tmp_path.iterdir())  # nothing half-written
    with pytest.raises(ValueError, match="long_name"):
        io.write_dataset(
            ds, tmp_path / "x.nc", stage="ensemble", blocks={"v": io.BlockVariable(("a", "b"), {"units": "1"}, short)}
        )

    def whole():
        yield 2, np.full((1, 2), np.nan)
        yield 0, np.arange(4.0).reshape(2, 2)

    io.write_dataset(ds, tmp_path / "x.nc", stage="ensemble", blocks={"v": io.BlockVariable(("a", "b"), attrs, whole)})
    back = xr.open_dataset(tmp_path / "x.nc")["v"].values
    np.testing.assert_array_equal(back, [[0, 1], [2, 3], [np.nan, np.nan]])


def test_report_draws_and_lists_at_most_shown_realizations(four, written, tmp_path):
    """With 2 of 4 realizations shown, the page lists 2 per-realization rows and counts the other 2."""
    scene4, _, files, _ = four
    ens, corr = read_ensemble(written, 2)
    assert "gather_correlation" not in ens and ens.sizes["realization"] == 4
    assert corr.shape[:2] == (2, 2)
    np.testing.assert_array_equal(corr.values, xr.open_dataset(written)["gather_correlation"].values[:2, :2])
    out = tmp_path / "rep"
    out.mkdir()
    index = build_report(scene4, written, out, files, shown=2)
    page = index.read_text()
    for what in ("fitted faults", "thin lines", "gather correlations"):
        assert f"{what} of the first 2 of 4 realizations; the other 2 are counted in the statistics" in page, what
    assert page.count("First 2 of 4 rows listed; the other 2") == 2  # seeds, per-realization metrics
    assert "First 8 of 16 rows listed; the other 8" in page  # the recorded inputs of 2 of 4 realizations
    seeds = re.search(r"<h3>Realizations and seeds</h3><table>(.*?)</table>", page).group(1)
    assert seeds.count("<tr>") == 1 + 2
    # the files whose data the report read (1 strain, up to 4 models, 3 shots), not all 16 given
    listed = re.search(r"whose data the report read([^<]*):</p><table>(.*?)</table>", page)
    assert "the other 8 given were grouped by their attributes only" in listed.group(1)
    assert listed.group(2).count("<tr>") == 1 + 8
    assert {f"{f}.png" for f in report.figures.workflow_figures(scene4)} <= {p.name for p in out.iterdir()}
