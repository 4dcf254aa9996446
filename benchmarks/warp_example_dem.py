"""Reference throughput: Warp's own `example_dem` (3D discs on a HashGrid) timed on a device.

Prints one JSON line: particles, substeps, frames, seconds, particle-steps per second. The
example is Warp's (``warp/examples/core/example_dem.py``); where a Warp build ships without
its examples, pass the file with ``--example PATH``. It is a reference for the faulting
engine's figures on the same card (benchmarks/dem_throughput.py), not a comparison of equal
physics: the example has no bonds, no friction history and no walls.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import time

import warp as wp


def load_example(path: str | None):
    """The example module, from Warp's installed examples or from `path`."""
    if path is None:
        import warp.examples.core.example_dem as module

        return module
    spec = importlib.util.spec_from_file_location("example_dem", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda:0")
    parser.add_argument("--frames", type=int, default=100, help="timed frames (after 5 warm-up frames)")
    parser.add_argument("--example", default=None, help="path of example_dem.py if Warp has no examples")
    args = parser.parse_args()
    wp.config.quiet = True
    wp.init()
    module = load_example(args.example)
    with wp.ScopedDevice(args.device):
        example = module.Example(stage_path=None)
        for _ in range(5):
            example.step()
        wp.synchronize_device()
        start = time.perf_counter()
        for _ in range(args.frames):
            example.step()
        wp.synchronize_device()
        seconds = time.perf_counter() - start
    particles = len(example.x)
    steps = args.frames * example.sim_substeps
    print(
        json.dumps(
            {
                "benchmark": "warp_example_dem",
                "warp_version": wp.__version__,
                "device": str(wp.get_device(args.device)),
                "particles": particles,
                "substeps_per_frame": example.sim_substeps,
                "frames": args.frames,
                "seconds": seconds,
                "particle_steps_per_second": particles * steps / seconds,
            }
        )
    )


if __name__ == "__main__":
    main()
