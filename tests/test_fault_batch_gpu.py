"""Many realizations per GPU: the batch on CUDA gives each realization the bits of its run alone.

Run with ``pytest -m gpu`` on a machine with a CUDA device.
"""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
import xarray as xr

from pipeline.fault import driver
from pipeline.fault.batch_run import run_fault_batch
from tests.test_fault_batch import N_REAL, batch_case, check_batch_engine_matches_alone  # noqa: F401
from tests.test_fault_run import DATA_VARS

pytestmark = pytest.mark.gpu


@pytest.fixture(scope="module", autouse=True)
def need_cuda():
    wp.init()
    if not wp.is_cuda_available():
        pytest.skip("no CUDA device")


def test_batch_on_cuda_writes_the_files_of_the_runs_alone(batch_case, tmp_path):  # noqa: F811
    _, scene_path, packings = batch_case
    alone = [
        driver.run_fault(scene_path, pk, tmp_path / f"alone{r}.nc", device="cuda") for r, pk in enumerate(packings)
    ]
    batched = run_fault_batch(scene_path, packings, [tmp_path / f"batch{r}.nc" for r in range(N_REAL)], device="cuda")
    for a, b in zip(alone, batched, strict=True):
        with xr.open_dataset(a) as da, xr.open_dataset(b) as db:
            for var in DATA_VARS:
                assert np.array_equal(da[var].values, db[var].values), var


@pytest.mark.parametrize("fast_graphs", [False, True])
def test_batch_engine_on_cuda_with_and_without_fast_graphs_matches_alone(batch_case, fast_graphs):  # noqa: F811
    scene, _, packings = batch_case
    check_batch_engine_matches_alone(scene, packings, "cuda", fast_graphs)
