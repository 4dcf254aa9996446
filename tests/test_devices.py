"""Per-job device assignment: one GPU per concurrent DEM job, also with one GPU or none."""

from __future__ import annotations

import subprocess
import sys

import pytest

from pipeline.devices import acquire_device, release_devices

from .conftest import ROOT


@pytest.fixture(autouse=True)
def _locks(tmp_path, monkeypatch):
    monkeypatch.setenv("FAULTDEM_LOCK_DIR", str(tmp_path))
    monkeypatch.delenv("CUDA_VISIBLE_DEVICES", raising=False)
    yield
    release_devices()


def test_no_gpu_auto_is_cpu():
    assert acquire_device("auto", count=0) == "cpu"
    with pytest.raises(ValueError, match="no CUDA device"):
        acquire_device("cuda:auto", count=0)


def test_explicit_devices_checked():
    assert acquire_device("cpu", count=0) == "cpu"
    assert acquire_device("cuda", count=1) == "cuda:0"
    assert acquire_device("cuda:3", count=4) == "cuda:3"
    with pytest.raises(ValueError, match="only 2 CUDA"):
        acquire_device("cuda:2", count=2)
    with pytest.raises(ValueError, match="expected cpu"):
        acquire_device("tpu", count=2)


def _holder(count: int) -> subprocess.Popen:
    """A separate process that takes a GPU and holds it until its stdin closes."""
    code = (
        "import sys; from pipeline.devices import acquire_device; "
        f"print(acquire_device('cuda:auto', count={count}), flush=True); sys.stdin.read()"
    )
    return subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT
    )


def test_concurrent_jobs_get_distinct_gpus():
    holders = [_holder(4) for _ in range(4)]
    try:
        taken = sorted(h.stdout.readline().strip() for h in holders)
        assert taken == ["cuda:0", "cuda:1", "cuda:2", "cuda:3"]
        for spec in ("cuda:auto", "auto"):  # never a silent fall-back to the CPU
            with pytest.raises(ValueError, match="all 4 GPU"):
                acquire_device(spec, count=4)
    finally:
        for h in holders:
            h.communicate("")
    # once the jobs end, their GPUs are free again
    assert acquire_device("cuda:auto", count=4) == "cuda:0"


def test_single_gpu_shared_in_turn():
    first = _holder(1)
    try:
        assert first.stdout.readline().strip() == "cuda:0"
        with pytest.raises(ValueError, match="all 1 GPU"):
            acquire_device("cuda:auto", count=1)
    finally:
        first.communicate("")
    assert acquire_device("cuda:auto", count=1) == "cuda:0"


def test_two_jobs_per_gpu_spread_first(monkeypatch):
    monkeypatch.setenv("FAULTDEM_JOBS_PER_GPU", "2")
    holders = [_holder(2) for _ in range(4)]
    try:
        assert sorted(h.stdout.readline().strip() for h in holders) == ["cuda:0", "cuda:0", "cuda:1", "cuda:1"]
        with pytest.raises(ValueError, match="2 slot"):
            acquire_device("auto", count=2)
    finally:
        for h in holders:
            h.communicate("")
    monkeypatch.setenv("FAULTDEM_JOBS_PER_GPU", "0")
    with pytest.raises(ValueError, match="FAULTDEM_JOBS_PER_GPU"):
        acquire_device("auto", count=2)


def test_cuda_visible_devices_counts(monkeypatch):
    from pipeline.devices import cuda_device_count

    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "2,5")
    assert cuda_device_count() == 2
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "")
    assert cuda_device_count() == 0
