"""The stage registry: the one list of the chain's stages, their products and what they read.

Each :class:`Stage` names its product (the word a scene's ``outputs`` uses), the file it
writes, the scene key paths it reads itself, its upstream stages and its entry point. The
Snakemake rules, the validation of ``outputs``, the study, the ensemble and the report read
this module; nothing else lists the chain (docs/design.md §3).

Re-run triggers (docs/design.md §7): a stage's result depends on the scene only through the
key paths of :func:`sections_read` with ``cumulative=True`` (its own and its upstream stages'),
on the seed of its realization (per-realization stages) and on its code. :func:`slice_of`
collects exactly that into a small mapping; the workflow writes it to a file per stage and
realization, rewritten only when its content changes, and makes it an input of the stage's
job, so that Snakemake re-runs a stage exactly when something it depends on changed.

Adding a stage: one :class:`Stage` entry in :data:`STAGES` (in chain order) and one rule file
``workflow/rules/<name>.smk`` that calls the helpers of ``workflow/rules/common.smk``.
"""

from __future__ import annotations

import copy
import hashlib
import importlib
import importlib.util
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

if TYPE_CHECKING:
    from pipeline.config import Scene

#: Key path that stands for "the whole scene" in :attr:`Stage.reads`.
WHOLE_SCENE = "*"
#: Key paths that only group a stage's jobs and never change a result: left out of every
#: slice (:func:`slice_of`) and section digest (:func:`pipeline.io.section_sha256`), so that
#: regrouping re-runs nothing and refuses no file.
JOB_GROUPING_KEYS: tuple[str, ...] = ("acquisition.realizations_per_process", "numerics.realizations_per_gpu")


def consecutive_groups(count: int, per: int) -> list[list[int]]:
    """Realization indices ``0 .. count-1`` in consecutive groups of ``per`` (the last may be smaller).

    The jobs that run several realizations in one process (batched faulting, batched seismic
    modelling) group them this way, so a seed appended to the scene joins the last group only.
    """
    return [list(range(i, min(i + per, count))) for i in range(0, count, per)]


@dataclass(frozen=True)
class Stage:
    """One stage of the chain.

    Parameters
    ----------
    name : str
        Stage name: the rule name, the ``stage`` attribute of its files, ``python -m pipeline.<module>``.
    product : str
        What the scene's ``outputs`` calls the result (``dem`` for the fault stage).
    filename : str
        The file (or, for the report, the folder's page) it writes.
    reads : tuple of str
        Scene key paths (``"grid"``, ``"dem.bond_range_factor"``, ``"materials.*.vp0"``: that
        key of every material) the stage reads itself; ``"*"`` for the whole scene. The
        upstream stages' key paths are added by :func:`sections_read`.
    upstream : tuple of str
        Stages whose files it reads.
    module : str
        Python module of its entry point (``python -m <module>``).
    code : tuple of str
        Modules whose source is the stage's code (a change re-runs the stage).
    spec : str
        Module whose ``FILE_SPEC`` (variable name -> :class:`pipeline.io.VarSpec`) specifies
        the file the stage writes; readers take their expectations from it (:func:`file_spec`).
    per_realization : bool
        One job per realization (``r<k>/<filename>``), else one per scene.
    optional_upstream : tuple of str
        Upstream stages read only when the scene asks for their product (the ensemble reads
        shots.nc only if ``outputs`` include ``shots``).
    folder : str
        Sub-folder of the scene's results for a per-scene stage's file (``report``).
    requested_by : str
        A stage made whenever the scene asks for this product, not a scene output of its own
        (the image ensemble with ``image``).
    """

    name: str
    product: str
    filename: str
    reads: tuple[str, ...]
    upstream: tuple[str, ...]
    module: str
    code: tuple[str, ...]
    spec: str = ""
    per_realization: bool = True
    optional_upstream: tuple[str, ...] = ()
    folder: str = ""
    requested_by: str = ""


#: The chain, in order. The one place that lists it.
STAGES: tuple[Stage, ...] = (
    Stage(
        "pack",
        "packing",
        "packing.nc",
        reads=("domain", "particles", "layers", "materials.*.particle_density", "dem.bond_range_factor"),
        upstream=(),
        module="pipeline.pack",
        code=("pipeline.pack", "pipeline.packing_kernels"),
        spec="pipeline.pack",
    ),
    Stage(
        "fault",
        "dem",
        "dem.nc",
        reads=(
            "fault",
            "snapshots",
            "dem",
            "numerics",
            *(f"materials.*.{key}" for key in ("stiffness_repulsion", "stiffness_attraction", "stiffness_tangential")),
            "materials.*.friction_static",
            "materials.*.friction_dynamic",
        ),
        upstream=("pack",),
        module="pipeline.fault",
        code=("pipeline.fault",),
        spec="pipeline.fault.spec",
    ),
    Stage(
        "grid",
        "strain",
        "strain.nc",
        reads=("grid",),
        upstream=("fault",),
        module="pipeline.grid",
        code=("pipeline.grid", "pipeline.strain"),
        spec="pipeline.grid",
    ),
    Stage(
        "rockphys",
        "model",
        "model.nc",
        reads=("rockphys", "materials.*.vp0", "materials.*.rho0"),
        upstream=("grid",),
        module="pipeline.rockphys",
        code=("pipeline.rockphys",),
        spec="pipeline.rockphys",
    ),
    Stage(
        "seismic",
        "shots",
        "shots.nc",
        reads=("acquisition",),
        upstream=("rockphys",),
        module="pipeline.seismic",
        code=("pipeline.seismic",),
        spec="pipeline.seismic.spec",
    ),
    Stage(
        "image",
        "image",
        "image.nc",
        reads=("image",),
        upstream=("seismic", "rockphys"),
        module="pipeline.image",
        code=("pipeline.image.driver", "pipeline.image.solver", "pipeline.image.operators"),
    ),
    Stage(
        "image_ensemble",
        "image_ensemble",
        "image_ensemble.nc",
        reads=("ensemble.fault_zone_threshold",),
        upstream=("image", "grid"),
        module="pipeline.image.ensemble",
        code=("pipeline.image.ensemble",),
        per_realization=False,
        requested_by="image",
    ),
    Stage(
        "vtk",
        "vtk",
        "vtk/particles.pvd",
        reads=(),  # the strain options come from strain.nc's attributes
        upstream=("fault", "grid"),
        module="pipeline.vtk",
        code=("pipeline.vtk", "pipeline.strain"),
    ),
    Stage(
        "ensemble",
        "ensemble",
        "ensemble.nc",
        reads=("ensemble", "realizations", "outputs"),
        upstream=("fault", "grid", "rockphys", "seismic"),
        module="pipeline.ensemble",
        code=("pipeline.ensemble", "pipeline.metrics"),
        per_realization=False,
        optional_upstream=("seismic",),
    ),
    Stage(
        "report",
        "report",
        "index.html",
        reads=(WHOLE_SCENE,),
        upstream=("ensemble", "fault", "grid", "rockphys", "seismic", "image_ensemble"),
        module="pipeline.report",
        code=("pipeline.report", "pipeline.plotting"),
        per_realization=False,
        optional_upstream=("seismic", "image_ensemble"),
        folder="report",
    ),
)

BY_NAME: dict[str, Stage] = {s.name: s for s in STAGES}
BY_PRODUCT: dict[str, Stage] = {s.product: s for s in STAGES}
#: Products a scene may request, in chain order (the schema's ``outputs`` enum is checked against it).
PRODUCTS: tuple[str, ...] = tuple(s.product for s in STAGES if not s.requested_by)
#: Stages with one job per realization, in chain order.
PER_REALIZATION: tuple[Stage, ...] = tuple(s for s in STAGES if s.per_realization)


def stage(name: str) -> Stage:
    """The stage called ``name``; KeyError naming the known stages otherwise."""
    try:
        return BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown stage {name!r} (known: {', '.join(BY_NAME)})") from None


def of_product(product: str) -> Stage:
    """The stage that writes ``product`` (``dem`` -> fault)."""
    try:
        return BY_PRODUCT[product]
    except KeyError:
        raise KeyError(f"unknown product {product!r} (known: {', '.join(BY_PRODUCT)})") from None


def wanted(scene: Scene, name: str) -> bool:
    """Whether the scene asks for stage ``name``'s product, or for the product that brings it."""
    s = stage(name)
    return scene.wants(s.requested_by) if s.requested_by else scene.wants(s.product)


def requested_products(scene: Scene) -> tuple[str, ...]:
    """The products to make for the scene: its ``outputs`` and those they bring, in chain order."""
    return tuple(s.product for s in STAGES if wanted(scene, s.name))


def inputs_of(name: str, scene: Scene | None = None) -> tuple[str, ...]:
    """The stages whose files stage ``name`` reads (its direct upstream), less optional ones
    the scene does not ask for."""
    s = stage(name)
    return tuple(u for u in s.upstream if scene is None or u not in s.optional_upstream or wanted(scene, u))


def upstream_of(name: str, scene: Scene | None = None) -> tuple[str, ...]:
    """All stages that ``name`` depends on, directly or not, in chain order.

    With ``scene``, optional upstream stages the scene does not ask for are left out.
    """
    found: set[str] = set()

    def visit(n: str) -> None:
        s = stage(n)
        for up in s.upstream:
            if scene is not None and up in s.optional_upstream and not wanted(scene, up):
                continue
            if up not in found:
                found.add(up)
                visit(up)

    visit(name)
    return tuple(s.name for s in STAGES if s.name in found)


def chain_to(name: str, scene: Scene | None = None) -> tuple[str, ...]:
    """``name`` and every stage it depends on, in chain order."""
    return (*upstream_of(name, scene), name)


def sections_read(name: str, cumulative: bool = True, scene: Scene | None = None) -> tuple[str, ...]:
    """Scene key paths that stage ``name`` depends on.

    Parameters
    ----------
    name : str
        A stage.
    cumulative : bool
        Include the key paths of every upstream stage (what the stage's result depends on);
        False: only those the stage reads itself.
    scene : Scene, optional
        Leave out optional upstream stages the scene does not ask for.

    Returns
    -------
    tuple of str
        Dotted key paths in chain order, without duplicates or paths inside another listed
        one; ``("*",)`` for the whole scene.
        Per-realization stages also depend on the seed of their realization, which is not a
        key path (see :func:`slice_of`).
    """
    names = chain_to(name, scene) if cumulative else (name,)
    paths: list[str] = []
    for n in names:
        for p in stage(n).reads:
            if p not in paths:
                paths.append(p)
    if WHOLE_SCENE in paths:
        return (WHOLE_SCENE,)
    # a key path inside another one listed (dem.bond_range_factor inside dem) adds nothing
    return tuple(p for p in paths if not any(p.startswith(f"{q}.") for q in paths))


def file_spec(name: str, variables: Iterable[str] | None = None) -> dict[str, Any]:
    """The writer's specification of stage ``name``'s file, or of some of its ``variables``.

    Returns a mapping of variable name to :class:`pipeline.io.VarSpec` for
    :func:`pipeline.io.read_dataset`. KeyError names a variable the writer does not specify.
    """
    s = stage(name)
    if not s.spec:
        raise KeyError(f"stage {name!r} has no file specification")
    spec = importlib.import_module(s.spec).FILE_SPEC
    if variables is None:
        return dict(spec)
    missing = [v for v in variables if v not in spec]
    if missing:
        raise KeyError(f"{s.filename} ({s.spec}.FILE_SPEC) does not specify {', '.join(missing)}")
    return {v: spec[v] for v in variables}


def lookup(raw: Any, path: str) -> Any:
    """The value at dotted key path ``path`` of a scene mapping (None where absent).

    A ``*`` component stands for every key of a mapping: ``materials.*.vp0`` gives
    ``{material: vp0}``.
    """
    if path == WHOLE_SCENE:
        return raw
    key, _, rest = path.partition(".")
    if not isinstance(raw, Mapping):
        return None
    if key == "*":
        return {k: lookup(v, rest) if rest else v for k, v in raw.items()}
    if key not in raw:
        return None
    return lookup(raw[key], rest) if rest else raw[key]


def depended_value(raw: Any, path: str) -> Any:
    """:func:`lookup` less the :data:`JOB_GROUPING_KEYS` inside ``path`` (what a result can depend on)."""
    node = lookup(raw, path)
    inner = [k for k in JOB_GROUPING_KEYS if path == WHOLE_SCENE or k.startswith(f"{path}.")]
    if path in JOB_GROUPING_KEYS:
        return None
    if not inner or not isinstance(node, Mapping):
        return node
    node = copy.deepcopy(dict(node))
    for key in inner:
        parts = key.split(".") if path == WHOLE_SCENE else key[len(path) + 1 :].split(".")
        parent = node
        for part in parts[:-1]:
            parent = parent.get(part) if isinstance(parent, Mapping) else None
        if isinstance(parent, dict):
            parent.pop(parts[-1], None)
    return node


def _module_files(module: str) -> list[Path]:
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        raise KeyError(f"module {module!r} not found")
    origin = Path(spec.origin)
    if spec.submodule_search_locations:  # a package: every module in it
        return sorted(origin.parent.rglob("*.py"))
    return [origin]


@cache
def code_version(name: str) -> str:
    """SHA-256 (16 hex digits) of the source of stage ``name``'s modules."""
    digest = hashlib.sha256()
    for module in stage(name).code:
        for path in _module_files(module):
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def slice_of(scene: Scene, name: str, realization: int | None = None) -> dict[str, Any]:
    """What stage ``name``'s result depends on: the values of its cumulative key paths, the
    seed of ``realization`` (per-realization stages) and the code version of every stage in
    its chain.

    Two scenes with equal slices give the same result for this stage (up to DEM chaos across
    machines), which is what lets the workflow skip it and the study share it.
    """
    s = stage(name)
    out: dict[str, Any] = {"stage": name}
    if s.per_realization:
        if realization is None:
            raise ValueError(f"stage {name!r} runs per realization: give the realization")
        out["realization"] = int(realization)
        out["seed"] = int(scene.seed_of(realization))
    out["sections"] = {p: depended_value(scene.raw, p) for p in sections_read(name, True, scene)}
    out["code"] = {n: code_version(n) for n in chain_to(name, scene)}
    return out


def slice_text(scene: Scene, name: str, realization: int | None = None) -> str:
    """:func:`slice_of` as canonical YAML (sorted keys)."""
    return yaml.safe_dump(slice_of(scene, name, realization), sort_keys=True)


def slice_key(scene: Scene, name: str, realization: int | None = None) -> str:
    """A 16-hex-digit digest of :func:`slice_of` (the study's folder names).

    Over canonical JSON (sorted keys), which is many times faster to make than YAML.
    """
    text = json.dumps(slice_of(scene, name, realization), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def write_if_changed(path: str | Path, text: str) -> bool:
    """Write ``text`` to ``path`` unless it already holds exactly that; True if written.

    An unchanged file keeps its modification time, so that Snakemake does not re-run the
    jobs that take it as input. The write is atomic (temporary file, then rename).
    """
    from pipeline.io import publish

    path = Path(path)
    try:
        if path.read_text() == text:
            return False
    except (FileNotFoundError, UnicodeDecodeError):
        pass
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_text(text)
    publish(tmp, path)
    return True


def resolved_scene_text(scene: Scene) -> str:
    """The resolved scene file every stage reads: a header line, then :meth:`Scene.to_yaml`."""
    return f"# resolved scene '{scene.name}' sha256 {scene.sha256}\n{scene.to_yaml()}"


def stages_in(scene: Scene, names: Iterable[str] | None = None) -> tuple[Stage, ...]:
    """Stages the scene's ``outputs`` need (their products or those of stages downstream)."""
    needed: set[str] = set()
    for product in requested_products(scene):
        needed.update(chain_to(of_product(product).name, scene))
    if names is not None:
        needed &= set(names)
    return tuple(s for s in STAGES if s.name in needed)
