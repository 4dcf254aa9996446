"""Which device a DEM job runs on: one realization per GPU, also with one GPU or none.

Snakemake's ``resources: gpu=1`` on the DEM rule (with ``--resources gpu=N``) bounds how
many DEM jobs run at once but does not say which GPU each gets. :func:`acquire_device`
does: for ``auto`` (or ``cuda:auto``) it takes an exclusive, non-blocking lock on the
first free GPU's lock file and returns ``cuda:K``; the lock is held until the process
exits, so N concurrent jobs on N GPUs each get their own. ``FAULTDEM_JOBS_PER_GPU=m``
gives each GPU m slots (jobs spread over the GPUs first), for sharing one GPU between
realizations. With no GPU, ``auto`` gives ``cpu``; with GPUs present but every slot
taken it fails rather than fall back to a CPU run that would take days. An explicit
``cpu``, ``cuda`` or ``cuda:K`` is returned as it is (after checking that the device
exists). ``CUDA_VISIBLE_DEVICES`` is respected: indices are of the visible devices.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import IO

_HELD: list[IO] = []  # lock files kept open for the life of the process


def cuda_device_count() -> int:
    """Number of CUDA devices visible to this process (0 without a driver)."""
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    if visible is not None:
        return len([v for v in visible.split(",") if v.strip() not in ("", "-1")])
    smi = shutil.which("nvidia-smi")
    if smi is None:
        return 0
    try:
        out = subprocess.run([smi, "-L"], capture_output=True, text=True, timeout=20, check=False).stdout
    except (OSError, subprocess.TimeoutExpired):
        return 0
    return sum(1 for line in out.splitlines() if line.startswith("GPU "))


def lock_dir() -> Path:
    """Folder of the per-GPU lock files (``FAULTDEM_LOCK_DIR`` or the system temp folder)."""
    return Path(os.environ.get("FAULTDEM_LOCK_DIR", tempfile.gettempdir()))


def jobs_per_gpu() -> int:
    """Concurrent DEM jobs allowed per GPU (``FAULTDEM_JOBS_PER_GPU``, default 1)."""
    value = os.environ.get("FAULTDEM_JOBS_PER_GPU", "1")
    if not value.isdigit() or int(value) < 1:
        raise ValueError(f"FAULTDEM_JOBS_PER_GPU={value!r}: expected a positive integer")
    return int(value)


def acquire_device(spec: str, count: int | None = None) -> str:
    """Resolve a device request to a Warp device name, locking a GPU for ``auto``.

    Parameters
    ----------
    spec : str
        ``auto``, ``cuda:auto``, ``cpu``, ``cuda`` or ``cuda:K``.
    count : int, optional
        Number of CUDA devices (default: :func:`cuda_device_count`).

    Returns
    -------
    str
        ``cpu`` or ``cuda:K``.

    Raises
    ------
    ValueError
        An unknown spec, a GPU index that does not exist, or ``auto``/``cuda:auto`` with
        every GPU slot taken (more concurrent jobs than GPUs: ``--resources gpu=N``).
    """
    n = cuda_device_count() if count is None else count
    if spec == "cpu":
        return "cpu"
    if spec == "cuda":
        spec = "cuda:0"
    if spec in ("auto", "cuda:auto"):
        if n == 0:
            if spec == "cuda:auto":
                raise ValueError("--device cuda:auto: no CUDA device is visible")
            return "cpu"
        folder = lock_dir()
        folder.mkdir(parents=True, exist_ok=True)
        tag = os.environ.get("CUDA_VISIBLE_DEVICES", "all").replace(",", "_") or "none"
        slots = jobs_per_gpu()
        for slot in range(slots):
            for k in range(n):
                handle = open(folder / f"faultdem-gpu-{tag}-{k}-{slot}.lock", "w")  # noqa: SIM115 - held open
                try:
                    fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    handle.close()
                    continue
                handle.write(f"{os.getpid()}\n")
                handle.flush()
                _HELD.append(handle)
                return f"cuda:{k}"
        raise ValueError(
            f"--device {spec}: all {n} GPU(s) x {slots} slot(s) are taken by other jobs "
            "(run Snakemake with --resources gpu=N for N GPUs, or set FAULTDEM_JOBS_PER_GPU)"
        )
    if spec.startswith("cuda:") and spec[5:].isdigit():
        k = int(spec[5:])
        if k >= n:
            raise ValueError(f"--device {spec}: only {n} CUDA device(s) are visible")
        return spec
    raise ValueError(f"--device {spec}: expected cpu, cuda, cuda:N, cuda:auto or auto")


def release_devices() -> None:
    """Drop every GPU lock this process holds (normally done by process exit)."""
    while _HELD:
        _HELD.pop().close()


#: Line Warp's native library prints on a machine without the NVIDIA driver.
_NO_CUDA_DRIVER_WARNING = "Could not find or load the NVIDIA CUDA driver"


def init_warp_quietly() -> None:
    """Initialise Warp without its banner and without the "no CUDA driver" warning.

    ``warp.config.quiet`` (``log_level`` in later Warp) silences the banner; the CUDA-driver warning comes from Warp's
    native library (``fprintf(stderr)``), so stderr's file descriptor is captured during
    ``wp.init()`` and everything else it printed is passed on. Works on Warp 1.5 and later.
    """
    import sys

    import warp as wp

    wp.config.quiet = True  # Warp <= 1.x before log levels
    if hasattr(wp, "LOG_WARNING"):  # later Warp: the banner is an INFO message
        wp.config.log_level = wp.LOG_WARNING
    try:
        stderr_fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # stderr is not a file (e.g. captured in-process)
        wp.init()
        return
    sys.stderr.flush()
    saved = os.dup(stderr_fd)
    with tempfile.TemporaryFile() as capture:
        os.dup2(capture.fileno(), stderr_fd)
        try:
            wp.init()
        finally:
            os.dup2(saved, stderr_fd)
            os.close(saved)
        capture.seek(0)
        text = capture.read().decode(errors="replace")
    kept = [line for line in text.splitlines() if _NO_CUDA_DRIVER_WARNING not in line]
    if kept:
        print("\n".join(kept), file=sys.stderr)
