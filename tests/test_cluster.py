"""The default scene on a real (one-node) SLURM cluster through Snakemake's SLURM executor.

`tests/cluster/slurm.sh start` installs SLURM and munge from the distribution's packages,
writes a one-node `slurm.conf` for this host and starts the daemons (it needs root, the way
CI runs; run them with `python -m pytest -m cluster`). The tests then check that

* every job of the default chain is submitted through SLURM: its job id is in Snakemake's
  log and in the controller's job-completion record, with state COMPLETED;
* the files equal those of a local run (values bit for bit; provenance times aside);
* a job cancelled with `scancel` while the workflow runs is resubmitted by the next
  invocation, and the final files are again identical;
* the GPU profile (workflow/profiles/slurm) asks for a GPU through `sbatch --gpus` (checked
  on the generated sbatch options of a dry submission), and the CPU-only profile
  (workflow/profiles/slurm-cpu) differs from it only in that request.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import yaml

from .conftest import ROOT

pytestmark = pytest.mark.cluster

SLURM_SH = ROOT / "tests" / "cluster" / "slurm.sh"
JOBCOMP_LOG = Path(os.environ.get("SLURM_STATE", "/var/lib/faultdem-slurm")) / "jobcomp.log"
PROFILES = ROOT / "workflow" / "profiles"
SNAKEMAKE = [sys.executable, "-m", "snakemake"]
SUBMITTED = re.compile(r"has been submitted with SLURM jobid (\d+)")
# Attributes and variables that record when or how long something ran, or where: they differ
# between any two runs, so the comparison leaves them out. Everything else must be equal.
VOLATILE_ATTRS = {"history", "created", "date_created", "date_modified", "host", "device"}
VOLATILE_WORDS = ("wall", "seconds", "timing", "elapsed", "throughput", "per_second", "rss")


def _workflow_copy(destination: Path) -> Path:
    """The tracked workflow files (what a user's clone holds) copied into `destination`."""
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    for name in files:
        if name.startswith(("results/", "logs/", ".snakemake/")):
            continue
        source = ROOT / name
        if source.is_file():
            target = destination / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)
    return destination


def _host_sized_profile(source: Path, destination: Path) -> Path:
    """`source` profile with CPU and memory requests capped at this host's size.

    The one-node test cluster has this machine's cores (2 in CI); the profile's requests are
    sized for real cluster nodes. Each job gets at most half the cores, so that two jobs run
    side by side as on a real cluster (and OpenMP threads do not compete with another job on
    an oversubscribed host). Only these numbers change: executor, status command, GPU request
    and everything else stay as the profile says.
    """
    profile = yaml.safe_load((source / "config.yaml").read_text())
    cpus = max(1, (os.cpu_count() or 1) // 2)
    mem_mb = int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20 * 0.8)
    for resources in [profile.get("default-resources", {}), *profile.get("set-resources", {}).values()]:
        if "cpus_per_task" in resources:
            resources["cpus_per_task"] = min(int(resources["cpus_per_task"]), cpus)
        if "mem_mb" in resources:
            resources["mem_mb"] = min(int(resources["mem_mb"]), mem_mb // 2)
    for rule, threads in profile.get("set-threads", {}).items():
        profile["set-threads"][rule] = min(int(threads), cpus)
    destination.mkdir(parents=True, exist_ok=True)
    (destination / "config.yaml").write_text(yaml.safe_dump(profile))
    return destination


def _snakemake(workdir: Path, *args: str, timeout: float = 1200) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(workdir))
    return subprocess.run([*SNAKEMAKE, *args], cwd=workdir, capture_output=True, text=True, timeout=timeout, env=env)


def _slurm_ids(text: str) -> set[str]:
    return set(SUBMITTED.findall(text))


def _controller_states() -> dict[str, str]:
    """Job id -> final state, from the controller's job-completion log."""
    states = {}
    if JOBCOMP_LOG.exists():
        for line in JOBCOMP_LOG.read_text().splitlines():
            job = re.search(r"JobId=(\d+)", line)
            state = re.search(r"JobState=(\w+)", line)
            if job and state:
                states[job[1]] = state[1]
    return states


def _volatile(name: str) -> bool:
    lowered = name.lower()
    return name in VOLATILE_ATTRS or any(word in lowered for word in VOLATILE_WORDS)


def _assert_same_files(run: Path, reference: Path) -> int:
    """Every NetCDF file under reference/results equals its twin under run/results."""
    files = sorted((reference / "results").rglob("*.nc"))
    assert files, "the reference run wrote no NetCDF file"
    for ref_file in files:
        twin = run / ref_file.relative_to(reference)
        assert twin.exists(), f"{twin} missing"
        with xr.open_dataset(ref_file) as a, xr.open_dataset(twin) as b:
            assert sorted(a.variables) == sorted(b.variables), ref_file
            for name in a.variables:
                if _volatile(name):
                    continue
                va, vb = a[name].values, b[name].values
                assert va.shape == vb.shape, f"{ref_file}:{name} shape"
                if va.dtype.kind in "fc":
                    assert np.array_equal(va, vb, equal_nan=True), f"{ref_file}:{name} differs"
                else:
                    assert np.array_equal(va, vb), f"{ref_file}:{name} differs"
            for key in a.attrs:
                if not _volatile(key):
                    assert a.attrs[key] == b.attrs.get(key), f"{ref_file}: attribute {key} differs"
    return len(files)


@pytest.fixture(scope="module")
def slurm_cluster():
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        pytest.skip("the SLURM test cluster needs root and apt-get (python -m pytest -m cluster)")
    start = subprocess.run(["bash", str(SLURM_SH), "start"], capture_output=True, text=True, timeout=900)
    assert start.returncode == 0, start.stdout + start.stderr
    yield
    subprocess.run(["bash", str(SLURM_SH), "stop"], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """The default scene run locally, the reference the cluster run must equal."""
    workdir = _workflow_copy(tmp_path_factory.mktemp("local"))
    proc = _snakemake(workdir, "--cores", "2")
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    return workdir


@pytest.fixture(scope="module")
def cluster_run(tmp_path_factory, slurm_cluster):
    """The default scene run through SLURM with the CPU-only profile (host-sized)."""
    workdir = _workflow_copy(tmp_path_factory.mktemp("slurm"))
    profile = _host_sized_profile(PROFILES / "slurm-cpu", workdir / "test-profile")
    proc = _snakemake(workdir, "--workflow-profile", str(profile), "--slurm-no-account")
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    return workdir, profile, proc.stdout + proc.stderr


def test_every_job_went_through_slurm_and_completed(cluster_run):
    workdir, _profile, log = cluster_run
    ids = _slurm_ids(log)
    planned = re.search(r"^total\s+(\d+)$", log, re.M)
    assert planned, "no job table in Snakemake's log"
    # every job but the target rule `all` (which has no command) is a SLURM job
    assert len(ids) == int(planned[1]) - 1, (ids, planned[1])
    states = _controller_states()
    for job_id in ids:
        assert states.get(job_id) == "COMPLETED", (job_id, states.get(job_id))
    assert (workdir / "results" / "demo" / "report" / "index.html").exists()


def test_cluster_files_equal_local_files(cluster_run, local_run):
    workdir, _profile, _log = cluster_run
    assert _assert_same_files(workdir, local_run) >= 10


def test_cancelled_job_is_resubmitted_and_files_stay_identical(cluster_run, local_run):
    workdir, profile, _log = cluster_run
    realization = workdir / "results" / "demo" / "r1"
    for name in ("dem.nc", "strain.nc", "model.nc", "shots.nc", "dem.checkpoint.npz"):
        (realization / name).unlink(missing_ok=True)
    env = dict(os.environ, PYTHONPATH=str(workdir))
    first = subprocess.Popen(
        [*SNAKEMAKE, "--workflow-profile", str(profile), "--slurm-no-account", "--retries", "0"],
        cwd=workdir,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    cancelled = None
    deadline = time.monotonic() + 600
    while cancelled is None and time.monotonic() < deadline and first.poll() is None:
        queue = subprocess.run(["squeue", "-h", "-o", "%i %T %k"], capture_output=True, text=True).stdout
        for line in queue.splitlines():
            job_id, state, comment = (line.split() + ["", "", ""])[:3]
            # the executor's comment names the rule and its wildcards: {run} is <scene>/r<k>
            fault_r1 = comment.startswith("rule_fault_wildcards") and comment.endswith("r1")
            if fault_r1 and state in ("RUNNING", "PENDING", "CONFIGURING"):
                subprocess.run(["scancel", job_id], check=True)
                cancelled = job_id
                break
        time.sleep(0.2)
    output, _ = first.communicate(timeout=600)
    assert cancelled is not None, "the DEM job of realization 1 was never seen in the queue\n" + output[-3000:]
    assert first.returncode != 0, "the workflow did not notice the cancelled job"
    assert _controller_states().get(cancelled) == "CANCELLED"
    assert not (realization / "dem.nc").exists()

    second = _snakemake(workdir, "--workflow-profile", str(profile), "--slurm-no-account")
    assert second.returncode == 0, second.stdout[-4000:] + second.stderr[-4000:]
    resubmitted = _slurm_ids(second.stdout + second.stderr)
    assert resubmitted and cancelled not in resubmitted
    states = _controller_states()
    assert all(states.get(job_id) == "COMPLETED" for job_id in resubmitted), states
    _assert_same_files(workdir, local_run)


def test_profiles_differ_only_in_the_gpu_request():
    gpu = yaml.safe_load((PROFILES / "slurm" / "config.yaml").read_text())
    cpu = yaml.safe_load((PROFILES / "slurm-cpu" / "config.yaml").read_text())
    assert gpu["executor"] == cpu["executor"] == "slurm"
    assert gpu["set-resources"]["fault"].pop("gpu") == 1
    assert cpu["set-resources"]["fault"].pop("gpu") == 0
    assert gpu == cpu


def test_gpu_profile_asks_sbatch_for_a_gpu(tmp_path):
    """The GPU form, checked without a GPU: the sbatch options generated for the DEM job."""
    from snakemake_executor_plugin_slurm.utils import set_gres_string

    profile = yaml.safe_load((PROFILES / "slurm" / "config.yaml").read_text())
    fault = profile["set-resources"]["fault"]

    class Job:
        resources = dict(fault)

    assert set_gres_string(Job()).strip() == "--gpus=1"
    Job.resources = dict(fault, gpu_model="h100")
    assert set_gres_string(Job()).strip() == "--gpus=h100:1"

    # and the dry run plans the chain with the GPU profile, the DEM job holding gpu=1
    workdir = _workflow_copy(tmp_path / "wf")
    proc = _snakemake(workdir, "-n", "--workflow-profile", str(PROFILES / "slurm"), "--slurm-no-account", timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert re.search(r"^fault\s+2$", proc.stdout, re.M), proc.stdout[-3000:]
