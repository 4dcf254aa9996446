"""The default scene's faulting is quasi-static: halving ``fault.rate`` changes the result by
less than the realization (seed) spread (docs/design.md §4.1, §8).

For each of a few seeds the default scene (config/config.yaml) is packed, faulted at
``fault.rate`` and at half of it, and gridded; the hanging-wall subsidence (mean vertical
displacement of the discs more than 15 m right of the basement fault's dip line, over the
throw) and the fault dip (:func:`pipeline.metrics.fit_fault_band` on the maximum shear strain
of the last snapshot) are compared. Slow (about seven CPU minutes); run directly to print the
numbers as JSON::

    PYTHONPATH=$PWD python tests/test_fault_quasistatic.py
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pipeline import grid, metrics, pack  # noqa: E402
from pipeline.config import load_scene  # noqa: E402
from pipeline.fault import driver  # noqa: E402

SEEDS = (1, 2, 3, 4, 5, 6, 7, 8)
MARGIN = 15.0  # [m] from the dip line: the rigidly moving part of the hanging wall


def _scene(tmp: Path, rate_factor: float) -> Path:
    raw = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    raw["fault"]["rate"] = raw["fault"]["rate"] * rate_factor
    raw["realizations"]["seeds"] = list(SEEDS)
    path = tmp / f"scene_rate{rate_factor:g}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def one_run(tmp: Path, scene_path: Path, k: int) -> dict[str, float]:
    """Pack, fault, grid realization k; subsidence over throw and dip at the last throw."""
    tag = f"{scene_path.stem}_r{k}"
    packing = tmp / f"packing_r{k}.nc"
    if not packing.exists():  # the same packing for both rates
        pack.run(argparse.Namespace(scene=str(scene_path), realization=k, out=str(packing)))
    dem = driver.run_fault(scene_path, packing, tmp / f"dem_{tag}.nc")
    strain = grid.run(
        argparse.Namespace(
            scene=str(scene_path),
            input=str(dem),
            out=str(tmp / f"strain_{tag}.nc"),
            plot=None,
            neighbour_factor=None,
            min_neighbours=None,
            min_isotropy=None,
            marker_bands=None,
        )
    )
    scene = load_scene(scene_path)
    f = scene.fault
    with xr.open_dataset(dem) as ds:
        x0, z0 = ds["x"].values[0], ds["z"].values[0]
        dz = ds["z"].values[-1] - z0
        throw = float(ds["throw"].values[-1])
        side = 1.0 if f.dip_direction == "right" else -1.0
        trace = f.x0 + side * z0 / math.tan(math.radians(f.dip))
        hanging = side * (x0 - trace) > MARGIN
        subsidence = float(-np.mean(dz[hanging]) / throw)
        relax = float(ds.attrs["relax_force_ratio"])
    with xr.open_dataset(strain) as s:
        mask = s["rock_mask"].values[-1] == 1
        shear = np.where(mask, s["max_shear_strain"].values[-1], np.nan)
        fit = metrics.fit_fault_band(
            s["x"].values, s["z"].values, shear, scene.ensemble.threshold_max_shear_strain, f.dip_direction
        )
    return {"subsidence": subsidence, "dip": float(fit.dip), "flag": int(fit.flag), "relax_force_ratio": relax}


def measure(tmp: Path) -> dict:
    """Both rates for every seed, and the comparison."""
    out: dict = {"seeds": list(SEEDS), "runs": {}}
    for factor in (1.0, 0.5):
        scene_path = _scene(tmp, factor)
        out["runs"][f"rate_x{factor:g}"] = [one_run(tmp, scene_path, k) for k in range(len(SEEDS))]
    full, half = out["runs"]["rate_x1"], out["runs"]["rate_x0.5"]
    for key in ("subsidence", "dip"):
        a = np.array([r[key] for r in full])
        b = np.array([r[key] for r in half])
        out[key] = {
            "mean_rate": float(np.nanmean(a)),
            "mean_half_rate": float(np.nanmean(b)),
            "mean_change": float(np.nanmean(b - a)),  # paired by seed
            "seed_spread_rate": float(np.nanstd(a, ddof=1)),
            "seed_spread_half_rate": float(np.nanstd(b, ddof=1)),
        }
    return out


@pytest.mark.slow
def test_halving_the_loading_rate_changes_less_than_the_seed_spread(tmp_path):
    """The mean (paired) change of the dip is below the seed standard deviation at either
    rate; the subsidence of the hanging-wall block changes by less than 1 % of the throw
    (its seed spread is itself only ~0.01 %: the block moves with the base). Eight seeds:
    with three, one seed's half-rate band (92 degrees against 80) decided the mean change
    and the spread of three dips was itself too uncertain to compare with (2.5 and 5.7
    degrees; the test failed at a mean change of 4.4). Measured on a 2-core CPU (Warp
    1.20.1), seeds 1-8, rate 0.5 m/s and 0.25 m/s: subsidence/throw 1.00064 +- 0.00010 and
    1.00064 +- 0.00008, mean change -0.000005; dip 81.4 +- 2.7 and 81.8 +- 5.8 degrees, mean
    paired change +0.4 +- 2.0 (standard error). At least two dips are found at each rate."""
    res = measure(tmp_path)
    print(json.dumps(res, indent=1))
    dip = res["dip"]
    assert abs(dip["mean_change"]) < min(dip["seed_spread_rate"], dip["seed_spread_half_rate"])
    assert abs(res["subsidence"]["mean_change"]) < 0.01
    for runs in res["runs"].values():
        assert sum(math.isfinite(r["dip"]) for r in runs) >= 2


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        print(json.dumps(measure(Path(tmp)), indent=1))
