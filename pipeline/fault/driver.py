"""The faulting stage: settle, bond, fault, snapshot (``python -m pipeline.fault``).

Recipe (docs/design.md §3, §4.1; docs/contracts.md, dem.nc):

1. read ``packing.nc`` (x, z, radius, mass, material, layer) and the scene;
2. build the engine: contact law per material pair, the fault's rigid boundaries, the time
   step from ``numerics.dt_safety`` (refused above the stability bound);
3. settle under gravity to static equilibrium: until the mean unbalanced force over the mean
   contact force (the PFC 'mechanical ratio', :meth:`DEMEngine.force_balance`; with
   rotation the unbalanced torque over the radius counts as well) is below
   ``numerics.settle_force_ratio`` and KE / (M g H) below ``numerics.settle_ke_tolerance``
   (checked every :data:`CHUNK` steps; failing past ``numerics.settle_max_time``). Settling
   uses the damping ``numerics.settle_damping_ratio`` of critical (the paper's nu is about
   1e-5 of critical, :mod:`pipeline.fault.kernels`, and would take minutes of model time to
   remove the settling motion); faulting uses ``dem.damping``;
4. bond every pair with gap < r0. The bonds are born at rest length R_i + R_j, so pairs with
   a gap start in tension and the elastic energy jumps; relax the bonded assembly (walls
   fixed, the settling damping) until the same criterion holds again, then save the
   reference (throw 0). How it went is recorded in dem.nc (``relax_*``,
   ``elastic_energy_settled/bonded/relaxed``). The relaxation writes no checkpoint: a run
   killed in it resumes from the last settling checkpoint and repeats it bit for bit;
5. move the hanging-wall boundaries along the slip vector, the rate rising from 0 to
   ``fault.rate`` along a half cosine over ``fault.ramp_time`` (:mod:`pipeline.fault.boundaries`),
   saving each requested throw (the first step at which the wall reaches it), and stop at
   the largest one;
6. write ``dem.nc`` atomically. Checkpoints (``--resume``) are written every
   ``numerics.checkpoint_every`` steps (at the next chunk boundary) and removed on success.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import logging
import math
import os
import sys
import tempfile
import time
import zipfile
import zlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import xarray as xr

from pipeline.cli import StageError, stage_entry, stage_parser
from pipeline.config import ConfigError, Scene, load_scene
from pipeline.fault.boundaries import fault_boundaries
from pipeline.fault.engine import ContactMaterial, DEMEngine, DEMError
from pipeline.io import InputError, check_discs, output_errors, read_dataset, sha256_of, write_dataset

log = logging.getLogger("pipeline.fault")

#: steps between host checks (settling criterion, checkpoints, progress); a constant so
#: that a run's step sequence does not depend on the device or on interruptions.
CHUNK = 500
#: Checkpoint layout: ``meta/format`` names it, ``meta/version`` versions it.
CHECKPOINT_FORMAT = "faultdem-dem-checkpoint"
CHECKPOINT_VERSION = 2
CHECKPOINT_META = ("key", "phase", "settle_steps", "settle_ke", "n_bonds", "wall_settle", "wall_fault", "n_snapshots")

#: What this stage reads of packing.nc (specified by the pack stage).
PACKING_READ = ("x", "z", "radius", "mass", "material", "layer")


def read_packing(path: str | Path, scene: Scene) -> xr.Dataset:
    """Read and check ``packing.nc`` against the scene.

    Raises
    ------
    InputError
        Missing variables, wrong units, NaN or infinite values, non-positive radius/mass,
        radii or centres outside the scene's particle range and domain, unknown material,
        a packing of other scene sections.
    """
    from pipeline import stages

    ds = read_dataset(path, stages.file_spec("pack", PACKING_READ), scene=scene)
    n = ds.sizes.get("particle", 0)
    if n == 0:
        raise InputError(f"{path}: no particles")
    for name in ("radius", "mass"):
        if np.any(ds[name].values <= 0):
            raise InputError(f"{path}: variable '{name}' holds non-positive values")
    for name in ("x", "z"):
        if not np.all(np.isfinite(ds[name].values)):
            raise InputError(f"{path}: variable '{name}' holds non-finite values")
    check_discs(path, ds["radius"].values, scene, ds["x"].values, ds["z"].values)
    mat = ds["material"].values
    if mat.dtype.kind not in "iu" or mat.min() < 0 or mat.max() >= len(scene.material_names):
        raise InputError(
            f"{path}: variable 'material' must hold integer indices 0..{len(scene.material_names) - 1} "
            f"(materials {', '.join(scene.material_names)})"
        )
    return ds


def build_engine(scene: Scene, packing: xr.Dataset, device: str = "cpu") -> DEMEngine:
    """The engine for a scene and a packing (time step checked against its bound).

    Raises
    ------
    ConfigError
        The scene's time step exceeds the stability bound.
    """
    fault = scene.fault
    max_throw = max(scene.snapshots.throws)
    r_min = scene.particles.radius_min
    if scene.uncalibrated_materials:
        raise ConfigError(
            f"materials.{scene.uncalibrated_materials[0]}: stated as rock_properties; resolve the scene first "
            "(python -m pipeline.validate --scene S.yaml --write resolved.yaml)"
        )
    mats = [
        ContactMaterial(
            m.stiffness_repulsion, m.stiffness_attraction, m.stiffness_tangential, m.friction_static, m.friction_dynamic
        )
        for m in scene.materials.values()
    ]
    bounds = fault_boundaries(
        scene.domain.width,
        scene.domain.height,
        fault.x0,
        fault.dip,
        fault.dip_direction,
        fault.direction,
        rate=fault.rate,
        friction=scene.dem.wall_friction,
        wall_height=2.0 * scene.domain.height + max_throw,
        ramp_time=fault.ramp_time,
    )
    num = scene.numerics
    try:
        return DEMEngine(
            packing["x"].values,
            packing["z"].values,
            packing["radius"].values,
            packing["mass"].values,
            packing["material"].values.astype(np.int32),
            mats,
            bounds,
            gravity=scene.dem.gravity,
            damping=scene.dem.damping,
            bond_range=scene.bond_range if scene.dem.bonds else 0.0,
            bonds=scene.dem.bonds,
            friction=scene.dem.friction,
            rotation=scene.dem.rotation,
            dt_safety=num.dt_safety,
            mass_scaling=num.mass_scaling,
            precision=num.precision,
            skin=num.skin * r_min,
            neighbour_capacity=num.neighbour_capacity,
            max_slip=fault.slip_for_throw(max_throw),
            device=device,
            batch=CHUNK,
        )
    except DEMError as exc:
        if "stability bound" in str(exc):
            raise ConfigError(f"numerics.dt_safety: {exc}") from None
        raise StageError(str(exc)) from None


class _Progress:
    """A tqdm bar on a terminal (throw, steps/s, ETA); nothing in logs."""

    def __init__(self, total: int, desc: str) -> None:
        self.bar = None
        if sys.stderr.isatty():
            with contextlib.suppress(ImportError):
                from tqdm import tqdm

                self.bar = tqdm(
                    total=total, desc=desc, unit="step", unit_scale=True, file=sys.stderr, dynamic_ncols=True
                )

    def update(self, steps: int, **postfix: str) -> None:
        if self.bar is not None:
            self.bar.update(steps)
            if postfix:
                self.bar.set_postfix(postfix, refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class CheckpointError(ValueError):
    """A checkpoint that cannot be resumed from (damaged, truncated, another format)."""


def checkpoint_checksum(entries: dict[str, np.ndarray]) -> str:
    """SHA-256 over a checkpoint's entries (name, dtype, shape, bytes), ``meta/checksum`` excluded."""
    digest = hashlib.sha256()
    for key in sorted(entries):
        if key == "meta/checksum":
            continue
        arr = np.ascontiguousarray(entries[key])
        digest.update(f"{key}|{arr.dtype.str}|{arr.shape}|".encode())
        digest.update(arr.tobytes())
    return digest.hexdigest()


class FaultRun:
    """One faulting run: host-side bookkeeping around a :class:`DEMEngine`.

    Parameters
    ----------
    scene : Scene
    packing : xarray.Dataset
    device : str
    checkpoint : Path or None
        Where checkpoints go (None: no checkpoints).
    key : str
        Identifies the inputs; a checkpoint with another key is not resumed.
    """

    def __init__(self, scene: Scene, packing: xr.Dataset, device: str, checkpoint: Path | None, key: str) -> None:
        self.scene = scene
        self.packing = packing
        self.engine = build_engine(scene, packing, device)
        self.checkpoint = checkpoint
        self.key = key
        eng = self.engine
        self.tau = eng.tau
        self.ref_energy = float(np.sum(eng.mass_np)) * (scene.dem.gravity or 9.81) * scene.domain.height
        self.phase = "settle"
        self.settle_steps = 0
        self.settle_ke = math.nan
        mats = list(scene.materials.values())
        k_max = max(max(m.stiffness_repulsion, m.stiffness_attraction, m.stiffness_tangential) for m in mats)
        critical = 2.0 * math.sqrt(k_max * float(np.mean(eng.mass_np)))
        ratio = scene.numerics.settle_damping_ratio
        #: nu while settling and relaxing [kg/s per metre]
        self.settle_damping = ratio * critical if ratio > 0 else scene.dem.damping
        self.n_bonds = 0
        self.snapshots: list[dict[str, np.ndarray | float | int]] = []
        self.wall = {"settle": 0.0, "fault": 0.0}
        self.last_checkpoint = 0
        fault = scene.fault
        self.slip_targets = [fault.slip_for_throw(t) for t in scene.snapshots.throws]
        self.target_steps = [eng.steps_to_slip(s) for s in self.slip_targets]

    # ------------------------------------------------------------- checkpoints
    def save_checkpoint(self) -> None:
        """Write the full state atomically (temporary file, fsync, rename), with a checksum.

        The file is a NumPy ``.npz`` holding ``meta/format`` (:data:`CHECKPOINT_FORMAT`),
        ``meta/version`` (:data:`CHECKPOINT_VERSION`) and ``meta/checksum``, the SHA-256 of
        every other entry (:func:`checkpoint_checksum`).
        """
        if self.checkpoint is None:
            return
        state = {f"engine/{k}": v for k, v in self.engine.get_state().items()}
        meta = {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "key": self.key,
            "phase": self.phase,
            "settle_steps": self.settle_steps,
            "settle_ke": self.settle_ke,
            "n_bonds": self.n_bonds,
            "wall_settle": self.wall["settle"],
            "wall_fault": self.wall["fault"],
            "n_snapshots": len(self.snapshots),
        }
        for key, val in meta.items():
            state[f"meta/{key}"] = np.array(val)
        for i, snap in enumerate(self.snapshots):
            for key, val in snap.items():
                state[f"snap{i}/{key}"] = np.asarray(val)
        state["meta/checksum"] = np.array(checkpoint_checksum(state))
        path = self.checkpoint
        with output_errors(path):
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
            try:
                with os.fdopen(fd, "wb") as fh:
                    np.savez(fh, **state)
                    fh.flush()
                    os.fsync(fh.fileno())
                os.replace(tmp, path)
            except BaseException:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp)
                raise
        self.last_checkpoint = self.engine.steps_done

    def _read_checkpoint(self) -> dict[str, np.ndarray]:
        """The checkpoint's entries, checked; CheckpointError if it is unusable."""
        try:
            with np.load(self.checkpoint, allow_pickle=False) as data:
                files = {k: data[k] for k in data.files}
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
            raise CheckpointError(f"not a readable checkpoint ({type(exc).__name__}: {exc})") from None
        if str(files.get("meta/format", "")) != CHECKPOINT_FORMAT:
            raise CheckpointError("not a faultdem checkpoint (meta/format missing or different)")
        version = files.get("meta/version")
        if version is None or version.shape != () or int(version) != CHECKPOINT_VERSION:
            raise CheckpointError(f"format version {version}, this program reads version {CHECKPOINT_VERSION}")
        if "meta/checksum" not in files or str(files["meta/checksum"]) != checkpoint_checksum(files):
            raise CheckpointError("checksum mismatch (truncated or damaged)")
        missing = [k for k in CHECKPOINT_META if f"meta/{k}" not in files]
        if missing:
            raise CheckpointError(f"entries meta/{', meta/'.join(missing)} missing")
        return files

    def _check_engine_state(self, files: dict[str, np.ndarray]) -> None:
        """CheckpointError unless the saved engine arrays match this engine's shapes and types."""
        for key, ref in self.engine.get_state().items():
            saved = files.get(f"engine/{key}")
            if saved is None:
                raise CheckpointError(f"engine array '{key}' missing")
            if saved.shape != ref.shape or saved.dtype != ref.dtype:
                raise CheckpointError(
                    f"engine array '{key}' is {saved.dtype}{list(saved.shape)}, "
                    f"this run needs {ref.dtype}{list(ref.shape)}"
                )

    def _set_aside(self, reason: str) -> None:
        aside = self.checkpoint.with_name(self.checkpoint.name + ".corrupt")
        try:
            os.replace(self.checkpoint, aside)
            where = f"set aside as {aside}"
        except OSError as exc:
            where = f"could not be set aside ({exc.strerror}); it is ignored"
        log.warning("checkpoint %s is unusable: %s; %s; starting afresh", self.checkpoint, reason, where)

    def load_checkpoint(self) -> bool:
        """Restore from the checkpoint if it exists, is intact and matches the inputs.

        A checkpoint that cannot be used (zero bytes, random bytes, truncated, another
        format version, a checksum mismatch, arrays of another engine) is reported in one
        line, renamed ``<checkpoint>.corrupt`` and the run starts afresh; one of other
        inputs is ignored (and replaced by the next checkpoint).
        """
        if self.checkpoint is None or not self.checkpoint.is_file():
            return False
        try:
            files = self._read_checkpoint()
            if str(files["meta/key"]) != self.key:
                log.warning("checkpoint %s is from other inputs; starting afresh", self.checkpoint)
                return False
            self._check_engine_state(files)
            n_snapshots = int(files["meta/n_snapshots"])
            snapshots = []
            for i in range(n_snapshots):
                prefix = f"snap{i}/"
                snap = {k[len(prefix) :]: v for k, v in files.items() if k.startswith(prefix)}
                if not snap:
                    raise CheckpointError(f"snapshot {i} missing")
                snapshots.append(snap)
            self.engine.set_state({k[len("engine/") :]: v for k, v in files.items() if k.startswith("engine/")})
        except CheckpointError as exc:
            self._set_aside(str(exc))
            return False
        except DEMError as exc:  # e.g. another particle order: nothing was restored yet
            self._set_aside(str(exc))
            return False
        self.phase = str(files["meta/phase"])
        self.settle_steps = int(files["meta/settle_steps"])
        self.settle_ke = float(files["meta/settle_ke"])
        self.n_bonds = int(files["meta/n_bonds"])
        self.wall = {"settle": float(files["meta/wall_settle"]), "fault": float(files["meta/wall_fault"])}
        self.snapshots = snapshots
        self.last_checkpoint = self.engine.steps_done
        log.info("resumed from %s at step %d (%s)", self.checkpoint, self.engine.steps_done, self.phase)
        return True

    def _chunk(self, steps: int, moving: bool) -> None:
        t0 = time.perf_counter()
        try:
            self.engine.run(steps, moving=moving)
        except DEMError as exc:
            raise StageError(str(exc)) from None
        self.wall["fault" if moving else "settle"] += time.perf_counter() - t0
        every = self.scene.numerics.checkpoint_every
        if self.engine.steps_done // every > self.last_checkpoint // every:
            self.save_checkpoint()

    # ------------------------------------------------------------------ phases
    def settle(self) -> None:
        """Run until KE / (M g H) < tolerance; StageError past settle_max_time."""
        num = self.scene.numerics
        max_steps = int(math.ceil(num.settle_max_time / self.tau))
        bar = _Progress(max_steps, "settle")
        bar.update(self.engine.steps_done)
        while self.phase == "settle":
            self.settle_steps = self.engine.steps_done
            ke, force_ratio = self._equilibrium("settling")
            ratio = ke / self.ref_energy
            if self._at_rest(ke, force_ratio) and self.settle_steps > 0:
                self.settle_ke = ke
                self.phase = "bond"
                break
            if self.settle_steps >= max_steps:
                raise StageError(
                    f"settling did not converge: KE/(M g H) = {ratio:.3g} (numerics.settle_ke_tolerance "
                    f"{num.settle_ke_tolerance:g}), unbalanced/contact force {force_ratio:.3g} "
                    f"(numerics.settle_force_ratio {num.settle_force_ratio:g}) after {self.settle_steps} steps "
                    f"({self.settle_steps * self.tau:.3g} s > numerics.settle_max_time = {num.settle_max_time:g} s)"
                )
            self._chunk(CHUNK, moving=False)
            bar.update(CHUNK, ke=f"{ratio:.2e}", force=f"{force_ratio:.2e}")
        bar.close()
        log.info(
            "settled after %d steps (%.3g s), KE = %.4g J/m, unbalanced/contact force %.3g",
            self.settle_steps,
            self.settle_steps * self.tau,
            self.settle_ke,
            force_ratio,
        )

    def _equilibrium(self, what: str) -> tuple[float, float]:
        """Kinetic energy and unbalanced-over-contact force ratio now (blow-up checked)."""
        ke = self.engine.kinetic_energy()
        if not math.isfinite(ke):
            raise StageError(f"numerical blow-up while {what}: kinetic energy {ke}")
        return ke, self.engine.force_balance().ratio

    def _at_rest(self, ke: float, force_ratio: float) -> bool:
        num = self.scene.numerics
        return ke / self.ref_energy < num.settle_ke_tolerance and force_ratio < num.settle_force_ratio

    def _snapshot(self, throw: float) -> dict[str, np.ndarray | float | int]:
        eng = self.engine
        pos = eng.positions()
        vel = eng.velocities()
        return {
            "throw": float(throw),
            "x": pos[:, 0],
            "z": pos[:, 1],
            "vx": vel[:, 0],
            "vz": vel[:, 1],
            "broken": eng.broken_bonds().astype(np.int32),
            "ke": eng.kinetic_energy(),
            "ee": eng.elastic_energy(),
            "ge": eng.gravitational_energy(),
            "time": eng.fault_steps * self.tau,
            "step": eng.steps_done,
            "wall_throw": eng.slip * math.sin(math.radians(self.scene.fault.dip)),
        }

    def bond(self) -> None:
        """Form the bonds of the settled packing, relax it back to equilibrium, and record
        the reference snapshot (with how settling and relaxation ended)."""
        eng = self.engine
        num = self.scene.numerics
        _, settled_ratio = self._equilibrium("settling")
        ee_settled = eng.elastic_energy()
        self.n_bonds = eng.form_bonds()
        eng.evaluate()  # the bonded pairs in tension pull from this step on
        ee_bonded = eng.elastic_energy()
        log.info(
            "%d bonds formed (gap < r0 = %.4g m); elastic energy %.4g -> %.4g J/m",
            self.n_bonds,
            eng.r0,
            ee_settled,
            ee_bonded,
        )
        start = eng.steps_done
        max_steps = int(math.ceil(num.settle_max_time / self.tau))
        t0 = time.perf_counter()
        ke, ratio = self._equilibrium("relaxing the bonds")
        while self.n_bonds > 0 and not self._at_rest(ke, ratio):
            if eng.steps_done - start >= max_steps:
                raise StageError(
                    f"relaxation after bonding did not converge: unbalanced/contact force {ratio:.3g} "
                    f"(numerics.settle_force_ratio {num.settle_force_ratio:g}), KE/(M g H) "
                    f"{ke / self.ref_energy:.3g} after {eng.steps_done - start} steps "
                    f"(numerics.settle_max_time = {num.settle_max_time:g} s)"
                )
            try:
                eng.run(CHUNK, moving=False)
            except DEMError as exc:
                raise StageError(str(exc)) from None
            ke, ratio = self._equilibrium("relaxing the bonds")
        self.wall["settle"] += time.perf_counter() - t0
        relax = {
            "settle_force_ratio": settled_ratio,
            "relax_steps": eng.steps_done - start,
            "relax_force_ratio": ratio,
            "relax_kinetic_energy": ke,
            "elastic_energy_settled": ee_settled,
            "elastic_energy_bonded": ee_bonded,
            "elastic_energy_relaxed": eng.elastic_energy(),
        }
        log.info(
            "relaxed the bonds in %d steps (%.3g s): unbalanced/contact force %.3g, elastic energy %.4g J/m",
            relax["relax_steps"],
            relax["relax_steps"] * self.tau,
            ratio,
            relax["elastic_energy_relaxed"],
        )
        eng.set_damping(self.scene.dem.damping)
        # the reference snapshot carries the record (checkpointed with it)
        self.snapshots = [{**self._snapshot(0.0), **{f"record_{k}": v for k, v in relax.items()}}]
        self.phase = "fault"
        self.save_checkpoint()

    def fault(self) -> None:
        """Move the boundaries to each requested throw and record it."""
        eng = self.engine
        throws = self.scene.snapshots.throws
        total = self.target_steps[-1]
        bar = _Progress(total, "fault")
        bar.update(eng.fault_steps)
        for throw, target in zip(throws, self.target_steps, strict=True):
            if any(abs(float(s["throw"]) - throw) < 1e-12 for s in self.snapshots):
                continue
            while eng.fault_steps < target:
                m = min(CHUNK - eng.fault_steps % CHUNK, target - eng.fault_steps)
                self._chunk(m, moving=True)
                wall_throw = eng.slip * math.sin(math.radians(self.scene.fault.dip))
                bar.update(m, throw=f"{wall_throw:.2f} m")
            self.snapshots.append(self._snapshot(throw))
            wall = self.wall["fault"]
            log.info(
                "throw %.3g m reached at step %d (%d broken bonds; %.1f s, %.3g particle-steps/s)",
                throw,
                eng.steps_done,
                int(self.snapshots[-1]["broken"].sum()) // 2,
                wall,
                eng.n * eng.fault_steps / wall if wall > 0 else 0.0,
            )
        bar.close()
        self.phase = "done"

    def run(self) -> None:
        """All phases from wherever the run stands."""
        if self.phase in ("settle", "bond"):
            self.engine.set_damping(self.settle_damping)
        if self.phase == "settle":
            self.settle()
        if self.phase == "bond":
            self.bond()
        if self.phase == "fault":
            self.engine.set_damping(self.scene.dem.damping)
            self.fault()

    def _record(self) -> dict[str, float | int]:
        """How settling and the relaxation after bonding ended (from the reference snapshot)."""
        ref = self.snapshots[0]
        out = {}
        for key in _RECORD_NOTES:
            val = np.asarray(ref[f"record_{key}"])
            out[key] = int(val) if val.dtype.kind in "iu" else float(val)
        return out

    # ------------------------------------------------------------------ output
    def dataset(self) -> xr.Dataset:
        """The dem.nc dataset (docs/contracts.md)."""
        snaps = self.snapshots
        pk = self.packing
        eng = self.engine

        def stack(key: str) -> np.ndarray:
            return np.stack([np.asarray(s[key]) for s in snaps])

        def scalars(key: str, dtype: type = np.float64) -> np.ndarray:
            return np.array([s[key] for s in snaps], dtype=dtype)

        tp = ("throw", "particle")
        broken = stack("broken").astype(np.int32)
        mat_attrs = {k: v for k, v in pk["material"].attrs.items()}
        mat_attrs.setdefault("units", "1")
        mat_attrs.setdefault("long_name", "material index")
        layer_attrs = {k: v for k, v in pk["layer"].attrs.items()}
        layer_attrs.setdefault("units", "1")
        layer_attrs.setdefault("long_name", "layer index (bottom = 0)")
        ds = xr.Dataset(
            {
                "x": (tp, stack("x"), {"units": "m", "long_name": "disc centre x"}),
                "z": (
                    tp,
                    stack("z"),
                    {"units": "m", "long_name": "disc centre height above the base", "positive": "up"},
                ),
                "vx": (tp, stack("vx"), {"units": "m s-1", "long_name": "disc velocity x"}),
                "vz": (tp, stack("vz"), {"units": "m s-1", "long_name": "disc velocity z (up)"}),
                "broken_bonds": (tp, broken, {"units": "1", "long_name": "bonds of the disc broken so far"}),
                "broken_bonds_total": (
                    "throw",
                    broken.sum(axis=1).astype(np.int64) // 2,
                    {"units": "1", "long_name": "bonds broken so far (pairs)"},
                ),
                "kinetic_energy": ("throw", scalars("ke"), {"units": "J m-1", "long_name": "kinetic energy"}),
                "elastic_energy": (
                    "throw",
                    scalars("ee"),
                    {"units": "J m-1", "long_name": "energy stored in contact springs"},
                ),
                "gravitational_energy": (
                    "throw",
                    scalars("ge"),
                    {"units": "J m-1", "long_name": "potential energy m g z above the base"},
                ),
                "time": ("throw", scalars("time"), {"units": "s", "long_name": "time since faulting began"}),
                "step": ("throw", scalars("step", np.int64), {"units": "1", "long_name": "time step index"}),
                "wall_throw": (
                    "throw",
                    scalars("wall_throw"),
                    {"units": "m", "long_name": "vertical throw of the hanging-wall boundary"},
                ),
                "radius": ("particle", pk["radius"].values, {"units": "m", "long_name": "disc radius"}),
                "mass": (
                    "particle",
                    pk["mass"].values,
                    {"units": "kg m-1", "long_name": "disc mass per metre of thickness"},
                ),
                "material": ("particle", pk["material"].values.astype(np.int32), mat_attrs),
                "layer": ("particle", pk["layer"].values.astype(np.int32), layer_attrs),
                "z_initial": (
                    "particle",
                    stack("z")[0],
                    {"units": "m", "long_name": "height in the settled reference", "positive": "up"},
                ),
            },
            coords={"throw": ("throw", scalars("throw"), {"units": "m", "long_name": "vertical fault throw"})},
        )
        fault_steps = int(scalars("step", np.int64)[-1]) - int(scalars("step", np.int64)[0])
        wall_total = self.wall["settle"] + self.wall["fault"]
        info = eng.step_info
        ds.attrs.update(
            {
                "timestep": self.tau,
                "stability_bound": info.tau_max,
                "dt_safety": info.tau / info.base,
                "steps_total": int(eng.steps_done),
                "settle_steps": int(self.settle_steps),
                "fault_steps": fault_steps,
                "settle_time": self.settle_steps * self.tau,
                "settle_kinetic_energy": self.settle_ke,
                "settle_ke_ratio": self.settle_ke / self.ref_energy,
                "settle_force_ratio_tolerance": self.scene.numerics.settle_force_ratio,
                "settle_damping": self.settle_damping,
                "fault_damping": self.scene.dem.damping,
                "fault_rate": self.scene.fault.rate,
                "fault_ramp_time": eng.boundaries.ramp_time,
                "fault_ramp_steps": eng.ramp_steps,
                "fault_ramp_shape": "half-cosine slip rate: rate (1 - cos(pi t / ramp_time)) / 2 for t < ramp_time",
                **self._record(),
                "n_bonds_initial": int(self.n_bonds),
                "bonds_total": int(self.n_bonds),
                "bond_range": eng.r0,
                "n_particles": int(eng.n),
                "precision": eng.precision,
                "wall_time_settle": self.wall["settle"],
                "wall_time_fault": self.wall["fault"],
                "wall_time_total": wall_total,
                "particle_steps_per_second": eng.n * eng.steps_done / wall_total if wall_total > 0 else 0.0,
                "device": str(eng.device),
                "material_names": " ".join(self.scene.material_names),
            }
        )
        return ds


_RECORD_NOTES = {
    "settle_force_ratio": "mean unbalanced force / mean contact force at the end of settling",
    "relax_steps": "steps of the relaxation after bonding (walls fixed, settling damping)",
    "relax_force_ratio": "mean unbalanced force / mean contact force at the end of the relaxation",
    "relax_kinetic_energy": "kinetic energy at the end of the relaxation [J m-1]",
    "elastic_energy_settled": "elastic energy of the settled packing before bonding [J m-1]",
    "elastic_energy_bonded": "elastic energy just after bonding (bonds born at rest length R_i + R_j) [J m-1]",
    "elastic_energy_relaxed": "elastic energy after the relaxation [J m-1]",
}


def run_fault(
    scene_path: str | Path,
    input_path: str | Path,
    out_path: str | Path,
    device: str = "cpu",
    resume: bool = False,
    checkpoint: str | Path | None = None,
) -> Path:
    """Run the faulting stage end to end and write ``dem.nc``.

    Parameters
    ----------
    scene_path, input_path, out_path : path
        Scene YAML, packing.nc, dem.nc.
    device : str
        ``cpu``, ``cuda``, ``cuda:N``, ``auto`` or ``cuda:auto`` (see :mod:`pipeline.devices`).
    resume : bool
        Continue from the checkpoint if one matching these inputs exists.
    checkpoint : path, optional
        Checkpoint file (default ``<out>.checkpoint.npz``).

    Returns
    -------
    Path
        The written file.
    """
    scene = load_scene(scene_path)
    packing = read_packing(input_path, scene)
    device = _check_device(device)
    out_path = Path(out_path)
    ckpt = Path(checkpoint) if checkpoint else out_path.with_name(out_path.name + ".checkpoint.npz")
    key = f"{scene.sha256}:{sha256_of(input_path)}"
    runner = FaultRun(scene, packing, device, ckpt, key)
    if resume:
        runner.load_checkpoint()
    runner.run()
    realization = packing.attrs.get("realization")  # provenance carried down the chain
    path = write_dataset(
        runner.dataset(),
        out_path,
        stage="fault",
        scene=scene,
        inputs=[input_path],
        realization=None if realization is None else int(realization),
        seed=int(packing.attrs["seed"]) if "seed" in packing.attrs else None,
    )
    with contextlib.suppress(FileNotFoundError):
        ckpt.unlink()
    return path


def _check_device(device: str) -> str:
    """The Warp device a run uses (a GPU locked for ``auto``), or ConfigError naming why not."""
    import warp as wp

    from pipeline.devices import acquire_device, init_warp_quietly

    requested = device
    if device in ("auto", "cuda:auto"):  # lock a free GPU of our own for this job
        try:
            device = acquire_device(device)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    init_warp_quietly()
    try:
        wp.get_device(device)
    except (RuntimeError, ValueError) as exc:
        raise ConfigError(f"--device {device}: not available ({exc})") from None
    if device.startswith("cuda") and not wp.is_cuda_available():
        raise ConfigError(f"--device {device}: no CUDA device available")
    # a GPU-only Warp build has no CPU compiler: fail here, not at the first kernel launch
    if device == "cpu" and not wp.is_cpu_available():
        via = f" ({requested} found no free GPU)" if requested != device else ""
        raise ConfigError(
            f"--device cpu{via}: this Warp build cannot compile CPU kernels; run on a CUDA device "
            "or install a warp-lang build with CPU support"
        )
    return device


def build_parser() -> argparse.ArgumentParser:
    """The stage's argument parser."""
    parser = stage_parser("fault", "DEM faulting: settle, bond and fault a disc packing (dem.nc).")
    parser.add_argument("--input", required=True, help="packing.nc of the pack stage")
    parser.add_argument("--device", default="cpu", help="cpu | cuda | cuda:N | auto (own GPU, else CPU) | cuda:auto")
    parser.add_argument("--resume", action="store_true", help="continue from a matching checkpoint")
    parser.add_argument("--checkpoint", default=None, help="checkpoint file (default <out>.checkpoint.npz)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: ``python -m pipeline.fault --scene S --input packing.nc --out dem.nc``.

    With ``--batch`` (first or anywhere), several ``--input`` and ``--out`` files are run
    as one batch (:mod:`pipeline.fault.batch_run`).
    """
    args_list = list(sys.argv[1:] if argv is None else argv)
    if "--batch" in args_list:
        from pipeline.fault.batch_run import main as batch_main

        return batch_main([a for a in args_list if a != "--batch"])
    parser = build_parser()

    def run(args: argparse.Namespace) -> None:
        run_fault(args.scene, args.input, args.out, device=args.device, resume=args.resume, checkpoint=args.checkpoint)

    return stage_entry(run, parser, args_list)


if __name__ == "__main__":
    sys.exit(main())
