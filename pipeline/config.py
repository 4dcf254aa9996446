"""Scene configuration: validated, typed, one place for defaults and units.

The JSON schema ``workflow/schemas/config.schema.yaml`` is the single source of the keys,
their types, ranges and defaults; this module fills the defaults from it, adds the checks
a schema cannot express (mu_d <= mu_s, layer order, snapshots within the throw ...) and
builds frozen dataclasses. Units: metres, seconds, degrees, Pa, kg/m3 (see the schema).
Coordinates: x to the right, z upward (height above the model base).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import hashlib
import math
import os
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jsonschema
import yaml

from pipeline import stages

SCHEMA_PATH = Path(__file__).resolve().parent.parent / "workflow" / "schemas" / "config.schema.yaml"

#: Products a scene may request, in chain order (owned by the stage registry).
PRODUCTS = stages.PRODUCTS


class ConfigError(ValueError):
    """A scene that cannot be used; the message is one line and names the key path."""


@dataclass(frozen=True)
class Domain:
    width: float
    height: float


@dataclass(frozen=True)
class Particles:
    distribution: str
    diameter_min: float
    diameter_max: float

    @property
    def radius_min(self) -> float:
        return 0.5 * self.diameter_min

    @property
    def radius_max(self) -> float:
        return 0.5 * self.diameter_max


@dataclass(frozen=True)
class Material:
    """One particle material. Stated as rock properties, its stiffnesses are None until the
    rock laboratory (:func:`pipeline.calibrate.inversion.resolve_scene`) derives them."""

    name: str
    stiffness_repulsion: float | None
    stiffness_attraction: float | None
    stiffness_tangential: float | None
    friction_static: float
    friction_dynamic: float
    particle_density: float
    vp0: float
    rho0: float
    rock_properties: dict[str, float] | None = None


@dataclass(frozen=True)
class Layer:
    material: str
    material_index: int
    bottom: float
    top: float


@dataclass(frozen=True)
class Fault:
    x0: float
    dip: float
    dip_direction: str
    direction: str
    throw: float
    rate: float
    ramp_time: float

    @property
    def ramp_slip(self) -> float:
        """Slip [m] during the loading ramp: ``rate * ramp_time / 2`` (half-cosine rate)."""
        return 0.5 * self.rate * self.ramp_time

    @property
    def slip_vector(self) -> tuple[float, float]:
        """Unit vector (ux, uz) of the hanging wall's motion.

        A normal fault moves the hanging wall down-dip, towards the side it lies on; a
        reverse fault moves it up-dip. The vertical component is -sin(dip) (normal).
        """
        dip = math.radians(self.dip)
        side = 1.0 if self.dip_direction == "right" else -1.0
        sense = 1.0 if self.direction == "normal" else -1.0
        ux = sense * side * math.cos(dip)
        uz = -sense * math.sin(dip)
        # cos(90 deg) is 6e-17, not 0: keep a vertical fault exactly vertical.
        return (0.0 if abs(ux) < 1e-15 else ux, uz)

    def slip_for_throw(self, throw: float) -> float:
        """Displacement along the fault [m] that gives a vertical ``throw`` [m]."""
        return throw / math.sin(math.radians(self.dip))


@dataclass(frozen=True)
class Snapshots:
    """Throws [m] at which the DEM state is saved; the last is ``fault.throw``, where the run ends."""

    throws: tuple[float, ...]


@dataclass(frozen=True)
class Dem:
    gravity: float
    damping: float
    bond_range_factor: float
    bonds: bool
    friction: bool
    wall_friction: float
    rotation: bool = False


@dataclass(frozen=True)
class Numerics:
    dt_safety: float
    mass_scaling: float
    precision: str
    skin: float
    neighbour_capacity: int
    settle_ke_tolerance: float
    settle_max_time: float
    checkpoint_every: int
    settle_force_ratio: float
    settle_damping_ratio: float
    realizations_per_gpu: int | str = 1  # or 'auto'


@dataclass(frozen=True)
class Window:
    x_min: float
    x_max: float
    z_min: float
    z_max: float


@dataclass(frozen=True)
class Grid:
    spacing: float
    window: Window
    marker_bands: int
    neighbour_factor: float
    min_neighbours: int
    min_isotropy: float


@dataclass(frozen=True)
class RockPhys:
    vp_law: str
    density_law: str
    gardner_a: float
    gardner_b: float
    fill_above_surface: str
    min_volume_ratio: float


@dataclass(frozen=True)
class Acquisition:
    shot_x: tuple[float, ...]
    source_depth: float
    receiver_x: tuple[float, ...]
    receiver_depth: float
    peak_frequency: float
    record_length: float
    components: tuple[str, ...]
    physics: str
    dx: float
    space_order: int
    min_points_per_wavelength: float
    absorbing_width: float
    top: str
    realizations_per_process: int  # workflow job grouping only (no result depends on it)


@dataclass(frozen=True)
class Image:
    """Reverse-time migration settings (stage ``image``; see the schema's ``image`` section)."""

    migration_velocity: str
    smoothing_length: float
    laplacian_filter: bool
    illumination_epsilon: float
    direct_wave_mute: bool
    memory_limit: float
    dx: float
    shots: int


@dataclass(frozen=True)
class Realizations:
    seeds: tuple[int, ...]


@dataclass(frozen=True)
class Ensemble:
    quantiles: tuple[float, ...]
    threshold_max_shear_strain: float
    threshold_volumetric_strain: float


@dataclass(frozen=True)
class Scene:
    """A validated scene. Build it with :func:`load_scene` or :func:`scene_from_dict`."""

    name: str
    description: str
    domain: Domain
    particles: Particles
    materials: dict[str, Material]
    layers: tuple[Layer, ...]
    fault: Fault
    snapshots: Snapshots
    dem: Dem
    numerics: Numerics
    grid: Grid
    rockphys: RockPhys
    acquisition: Acquisition | None
    realizations: Realizations
    ensemble: Ensemble
    outputs: tuple[str, ...]
    image: Image
    raw: dict[str, Any] = dataclasses.field(repr=False, compare=False)

    @property
    def material_names(self) -> tuple[str, ...]:
        """Material names; a material's index is its position here (YAML order)."""
        return tuple(self.materials)

    @property
    def bond_range(self) -> float:
        """Bond breakage gap r0 = bond_range_factor * R_min [m]."""
        return self.dem.bond_range_factor * self.particles.radius_min

    @property
    def uncalibrated_materials(self) -> tuple[str, ...]:
        """Materials stated as rock properties whose micro-parameters are not derived yet."""
        return tuple(n for n, m in self.materials.items() if m.stiffness_repulsion is None)

    def seed_of(self, realization: int) -> int:
        """Random seed of realization ``realization`` (0-based)."""
        seeds = self.realizations.seeds
        if not 0 <= realization < len(seeds):
            raise ConfigError(f"realizations.seeds: realization {realization} out of range 0..{len(seeds) - 1}")
        return seeds[realization]

    def to_yaml(self) -> str:
        """The resolved scene (defaults filled) as YAML."""
        return yaml.safe_dump(self.raw, sort_keys=False)

    @property
    def sha256(self) -> str:
        """SHA-256 of the resolved scene's canonical YAML."""
        return hashlib.sha256(yaml.safe_dump(self.raw, sort_keys=True).encode()).hexdigest()

    def wants(self, product: str) -> bool:
        """Whether the scene requests ``product`` (one of :data:`PRODUCTS`)."""
        return product in self.outputs

    def replace(self, **changes: Any) -> Scene:
        """A re-validated copy with dotted keys changed, e.g. ``{"numerics.dt_safety": 0.05}``."""
        raw = copy.deepcopy(self.raw)
        for dotted, value in changes.items():
            node = raw
            *parents, leaf = dotted.split(".")
            for key in parents:
                node = node.setdefault(key, {})
            node[leaf] = value
        return scene_from_dict(raw, source=f"{self.name} (modified)")


class SceneLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """YAML loader that reads ``7.8e9`` as a float (PyYAML's YAML 1.1 wants ``7.8e+9``) and
    refuses a key given twice in one mapping (plain YAML keeps the last silently).

    It parses with libyaml where PyYAML has it (about 10 times faster than the pure-Python
    parser, which dominated a stage's read of its scene); the safe constructor is PyYAML's
    either way."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, yaml.Mark] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:  # an unhashable key: the base class reports it
                break
            if duplicate:
                line = key_node.start_mark.line + 1
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key '{key}' (line {line}; first on line {seen[key].line + 1})"
                )
            seen[key] = key_node.start_mark
        return super().construct_mapping(node, deep=deep)


_FLOAT_PATTERN = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                   |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                   |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                   |[-+]?\.(?:inf|Inf|INF)
                   |\.(?:nan|NaN|NAN))$""",
    re.X,
)
SceneLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_PATTERN, list("-+0123456789."))


def coerce_yaml11_floats(data: Any) -> Any:
    """Turn strings such as ``"7.8e9"`` (read by a plain YAML 1.1 loader) into floats, in place.

    Snakemake reads config files with PyYAML's default loader, which keeps ``7.8e9`` as a
    string; the scene schema wants a number. Only strings that are floats under YAML 1.2
    are converted; every other value is left alone.
    """
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    for key, value in list(items):
        if isinstance(value, str) and _FLOAT_PATTERN.match(value) and any(c.isdigit() for c in value):
            data[key] = float(value.replace("_", ""))
        elif isinstance(value, dict | list):
            coerce_yaml11_floats(value)
    return data


class SceneTextError(ValueError):
    """Scene bytes that are not UTF-8 text."""


def parse_yaml_text(text: str) -> Any:
    """Parse YAML text with :class:`SceneLoader` (duplicate keys refused)."""
    return yaml.load(text, Loader=SceneLoader)  # noqa: S506 - SafeLoader subclass


def read_yaml(path: str | Path) -> Any:
    """Read a UTF-8 YAML file with :class:`SceneLoader`.

    Raises
    ------
    SceneTextError
        The file is not UTF-8 (the message gives the byte offset).
    """
    with open(path, "rb") as fh:
        data = fh.read()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneTextError(f"not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})") from None
    return parse_yaml_text(text)


@functools.lru_cache(maxsize=1)
def _load_schema() -> dict[str, Any]:
    """The scene schema, read once per process (parsing it dominates a scene's validation)."""
    schema = yaml.load(Path(SCHEMA_PATH).read_text(encoding="utf-8"), Loader=SceneLoader)  # noqa: S506 - safe
    schema["properties"]["outputs"]["items"] = {"enum": list(PRODUCTS)}  # the registry owns the names
    return schema


def _fill_defaults(validator_class: type) -> type:
    """A validator class that also fills ``default`` values into the instance."""
    validate_properties = validator_class.VALIDATORS["properties"]

    def set_defaults(validator, properties, instance, schema):
        if isinstance(instance, dict):
            for key, sub in properties.items():
                if isinstance(sub, dict) and "default" in sub and key not in instance:
                    instance[key] = copy.deepcopy(sub["default"])
        yield from validate_properties(validator, properties, instance, schema)

    return jsonschema.validators.extend(validator_class, {"properties": set_defaults})


def _path(error: jsonschema.ValidationError) -> str:
    parts = [str(p) for p in error.absolute_path]
    if error.validator == "required":
        missing = error.message.split("'")[1] if "'" in error.message else "?"
        parts.append(missing)
    if error.validator == "additionalProperties" and "'" in error.message:
        parts.append(error.message.split("'")[1])
    return ".".join(parts) if parts else "<scene>"


def _non_finite(data: Any, path: str = "") -> tuple[str, float] | None:
    """The first (key path, value) holding NaN or an infinity, in document order."""
    if isinstance(data, float) and not math.isfinite(data):
        return (path or "<scene>", data)
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    for key, value in items:
        found = _non_finite(value, f"{path}.{key}" if path else str(key))
        if found is not None:
            return found
    return None


def _check_finite(raw: dict[str, Any]) -> None:
    """Refuse NaN and infinities anywhere in the scene, naming the key.

    JSON Schema cannot say "finite": NaN passes every comparison it makes.
    """
    found = _non_finite(raw)
    if found is not None:
        raise ConfigError(f"{found[0]}: {found[1]} is not a finite number")


def _is_strict_integer(checker: Any, instance: Any) -> bool:
    """JSON Schema 2020-12 counts 2.0 as an integer; the scene does not (no silent conversion)."""
    return isinstance(instance, int) and not isinstance(instance, bool)


@functools.lru_cache(maxsize=1)
def _validator_class() -> type:
    base = jsonschema.Draft202012Validator
    strict = jsonschema.validators.extend(base, type_checker=base.TYPE_CHECKER.redefine("integer", _is_strict_integer))
    return _fill_defaults(strict)


def _schema_errors(raw: dict[str, Any]) -> None:
    schema = _load_schema()
    validator = _validator_class()(schema)
    # One pass fills the defaults and checks them: a default object (e.g. dem: {}) is
    # inserted before the validator descends into it, so its own defaults are filled too.
    errors = sorted(validator.iter_errors(raw), key=lambda e: list(e.absolute_path))
    if errors:
        err = errors[0]
        message = err.message.replace("\n", " ")
        if len(message) > 200:
            message = message[:200] + "..."
        if err.validator == "type" and "integer" in str(err.validator_value) and isinstance(err.instance, float):
            message += " (an integer is written without a decimal point)"
        raise ConfigError(f"{_path(err)}: {message}")


def _check(condition: bool, key: str, message: str) -> None:
    if not condition:
        raise ConfigError(f"{key}: {message}")


def _semantic_checks(raw: dict[str, Any]) -> None:
    d = raw["domain"]
    p = raw["particles"]
    _check(
        p["diameter_min"] <= p["diameter_max"],
        "particles.diameter_min",
        f"{p['diameter_min']} exceeds particles.diameter_max {p['diameter_max']}",
    )
    _check(
        p["diameter_max"] < min(d["width"], d["height"]),
        "particles.diameter_max",
        f"{p['diameter_max']} m does not fit the domain {d['width']} x {d['height']} m",
    )
    _check(
        raw["dem"]["friction"] or not raw["dem"]["rotation"],
        "dem.rotation",
        "true needs dem.friction: true (without tangential forces nothing turns a disc)",
    )
    for name, m in raw["materials"].items():
        _check(
            m["friction_dynamic"] <= m["friction_static"],
            f"materials.{name}.friction_dynamic",
            f"mu_d = {m['friction_dynamic']} exceeds mu_s = {m['friction_static']}",
        )
        _check_material_form(name, m, raw.get("calibration", {}))
    previous = 0.0
    for i, layer in enumerate(raw["layers"]):
        _check(
            layer["material"] in raw["materials"],
            f"layers.{i}.material",
            f"unknown material '{layer['material']}' (known: {', '.join(raw['materials'])})",
        )
        _check(
            layer["top"] > previous,
            f"layers.{i}.top",
            f"{layer['top']} must be above the previous layer's top {previous}",
        )
        previous = layer["top"]
    _check(
        previous >= d["height"],
        f"layers.{len(raw['layers']) - 1}.top",
        f"the layers end at {previous} m, below the domain height {d['height']} m",
    )
    f = raw["fault"]
    _check(0.0 < f["x0"] < d["width"], "fault.x0", f"{f['x0']} m is outside the domain (0, {d['width']})")
    throws = raw["snapshots"]["throws"]
    _check(
        all(b > a for a, b in zip(throws[:-1], throws[1:], strict=True)),
        "snapshots.throws",
        f"{throws} must be strictly increasing",
    )
    _check(
        throws[-1] <= f["throw"],
        "snapshots.throws",
        f"largest snapshot {throws[-1]} m exceeds fault.throw {f['throw']} m",
    )
    g = raw["grid"]
    w = g.setdefault("window", {"x_min": 0.0, "x_max": d["width"], "z_min": 0.0, "z_max": d["height"]})
    _check(w["x_min"] < w["x_max"], "grid.window.x_max", f"{w['x_max']} must exceed x_min {w['x_min']}")
    _check(w["z_min"] < w["z_max"], "grid.window.z_max", f"{w['z_max']} must exceed z_min {w['z_min']}")
    _check(
        w["x_max"] > 0.0 and w["x_min"] < d["width"],
        "grid.window",
        f"x {w['x_min']}..{w['x_max']} m does not overlap the domain x 0..{d['width']} m",
    )
    _check(
        w["z_max"] > 0.0 and w["z_min"] < d["height"],
        "grid.window",
        f"z {w['z_min']}..{w['z_max']} m does not overlap the domain z 0..{d['height']} m",
    )
    _check(
        g["spacing"] <= min(w["x_max"] - w["x_min"], w["z_max"] - w["z_min"]),
        "grid.spacing",
        f"{g['spacing']} m is larger than the grid window",
    )
    wants_shots = "shots" in raw["outputs"]
    _check(not wants_shots or "acquisition" in raw, "acquisition", "required when outputs include 'shots'")
    wants_image = "image" in raw["outputs"]
    _check(not wants_image or "acquisition" in raw, "acquisition", "required when outputs include 'image'")
    if "acquisition" in raw:
        a = raw["acquisition"]
        _check("shots" in a, "acquisition.shots", "is required")
        _check("receivers" in a, "acquisition.receivers", "is required")
        s, r = a["shots"], a["receivers"]
        _check(s["first"] <= s["last"], "acquisition.shots.last", f"{s['last']} is before first {s['first']}")
        _check(
            s["count"] == 1 or s["last"] > s["first"],
            "acquisition.shots.count",
            f"{s['count']} shots need last > first",
        )
        _check(r["first"] < r["last"], "acquisition.receivers.last", f"{r['last']} is before first {r['first']}")
        for key, x in (
            ("shots.first", s["first"]),
            ("shots.last", s["last"]),
            ("receivers.first", r["first"]),
            ("receivers.last", r["last"]),
        ):
            _check(
                w["x_min"] <= x <= w["x_max"],
                f"acquisition.{key}",
                f"{x} m is outside the grid window [{w['x_min']}, {w['x_max']}]",
            )
        _check(
            a["source_depth"] < d["height"],
            "acquisition.source_depth",
            f"{a['source_depth']} m is below the model base",
        )
        if a["physics"] == "acoustic":
            _check(
                set(a["components"]) <= {"pressure"},
                "acquisition.components",
                f"{a['components']} need physics: elastic (acoustic records pressure only)",
            )
        _check(
            a["dx"] <= g["spacing"] * 4,
            "acquisition.dx",
            f"{a['dx']} m is coarser than four model cells ({g['spacing']} m)",
        )


def _hanging_wall_side(raw: dict[str, Any], x: float) -> bool:
    """Whether ``x`` lies over the hanging wall (beyond the fault's surface trace)."""
    f, height = raw["fault"], raw["domain"]["height"]
    side = 1.0 if f["dip_direction"] == "right" else -1.0
    trace = f["x0"] + side * height / math.tan(math.radians(f["dip"]))
    return side * (x - trace) > 0.0


def _geometry_checks(raw: dict[str, Any]) -> None:
    """Checks of positions against the domain, made before any work (docs/design.md §3).

    With ``shots`` requested, sources and
    receivers must lie inside the region the seismic stage models (the grid window, depth
    below the initial surface from ``height - z_max`` to ``height - z_min``), also where the
    hanging wall of a normal fault has subsided by the largest snapshot throw (the throw the
    seismic stage models by default).
    """
    d = raw["domain"]
    w = raw["grid"]["window"]
    if "acquisition" not in raw or "shots" not in raw["outputs"]:
        return
    a = raw["acquisition"]
    s, r = a["shots"], a["receivers"]
    spacing = a["dx"]
    bottom = d["height"] - w["z_min"]  # depth of the modelled region's bottom below the initial surface
    surface = max(0.0, d["height"] - w["z_max"])  # shallowest rock the window holds
    throw = raw["snapshots"]["throws"][-1]
    normal = raw["fault"]["direction"] == "normal"
    points = {
        "acquisition.source_depth": (a["source_depth"], [s["first"], s["last"]]),
        "acquisition.receivers.depth": (r["depth"], [r["first"], r["last"]]),
    }
    for key, (depth, xs) in points.items():
        _check(
            surface + depth <= bottom - spacing,
            key,
            f"{depth} m below the surface is below the modelled region (grid.window z_min {w['z_min']} m "
            f"is {bottom} m below the initial surface; one acquisition.dx {spacing} m of margin)",
        )
        if normal and any(_hanging_wall_side(raw, x) for x in xs):
            _check(
                surface + throw + depth <= bottom - spacing,
                key,
                f"{depth} m below the hanging wall's surface, which subsides by the largest snapshot throw "
                f"{throw} m, is {surface + throw + depth:g} m deep: below the modelled region ({bottom} m below "
                f"the initial surface, grid.window z_min {w['z_min']} m, domain.height {d['height']} m); "
                "reduce the throw or the depth, or lower grid.window.z_min",
            )


#: Environment variables that raise the size limits of :func:`check_sizes`.
MEMORY_LIMIT_ENV = "FAULTDEM_MAX_MEMORY_GB"
STEPS_LIMIT_ENV = "FAULTDEM_MAX_STEPS"
DEFAULT_MEMORY_LIMIT_GB = 64.0
DEFAULT_STEPS_LIMIT = 1.0e9
#: Area fraction of a random disc packing (estimate of the particle count).
PACKING_FRACTION = 0.85
#: Largest wall displacement per DEM time step as a fraction of the smallest radius.
MAX_SLIP_PER_STEP = 0.05


def _limit(env: str, default: float) -> float:
    text = os.environ.get(env)
    if text is None or not text.strip():
        return default
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{env}: {text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{env}: {text!r} must be a positive finite number")
    return value


@dataclass(frozen=True)
class SizeEstimate:
    """Estimated sizes of a scene's work (orders of magnitude, for refusals up front).

    Attributes
    ----------
    particles : float
        Discs: ``0.85 W H / (pi E[R^2])``.
    dem_steps : float
        DEM time steps: settling at most ``settle_max_time / tau`` plus the faulting steps
        ``slip / (rate tau) + ramp_time / (2 tau)`` (the ramp's slip at half the rate), with
        ``tau = dt_safety sqrt(m_min / K_max)``.
    timestep : float
        DEM time step estimate tau [s].
    grid_points : float
        Strain-grid cells times saved throws.
    seismic_points : float
        Finite-difference nodes (absorbing layers included), 0 without shots.
    seismic_samples : float
        Time samples of one record (``record_length / dt``, dt at the Courant number 0.42).
    memory_bytes : dict
        Estimated peak memory of each stage [bytes].
    """

    particles: float
    dem_steps: float
    timestep: float
    grid_points: float
    seismic_points: float
    seismic_samples: float
    memory_bytes: dict[str, float]


def _ratio(a: float, b: float) -> float:
    """``a / b`` in floats; infinity where ``b`` underflowed to zero."""
    return a / b if b > 0.0 else math.inf


def _nodes(extent: float, step: float) -> float:
    """Nodes ``floor(extent / step) + 1`` as a float (no integer overflow for tiny steps)."""
    return float(_ratio(extent, step) // 1.0) + 1.0 if step > 0.0 else math.inf


def _stiffness_bound(material: dict[str, Any]) -> float:
    """Largest contact stiffness of a material [Pa]; for rock properties, an upper estimate from E.

    The rock laboratory measures E ~ 0.6 K on the shipped packings (a hexagonal lattice of normal
    springs has E = 2K/sqrt(3)); 2E bounds K from above, so the time step is not overestimated.
    """
    if "stiffness_repulsion" in material:
        return max(material[k] for k in STIFFNESS_KEYS)
    return 2.0 * material["rock_properties"]["youngs_modulus"]


def estimate_sizes(raw: dict[str, Any]) -> SizeEstimate:
    """Estimate particle count, DEM steps, grid points and memory of a validated raw scene."""
    d, p, num = raw["domain"], raw["particles"], raw["numerics"]
    dmin, dmax = p["diameter_min"], p["diameter_max"]
    mean_r2 = (dmin * dmin + dmin * dmax + dmax * dmax) / 12.0  # E[R^2] of diameters uniform in [dmin, dmax]
    particles = _ratio(PACKING_FRACTION * d["width"] * d["height"], math.pi * mean_r2)
    r_min = 0.5 * dmin
    mats = raw["materials"].values()
    k_max = max(_stiffness_bound(m) for m in mats)
    m_min = min(m["particle_density"] for m in mats) * math.pi * r_min * r_min * num["mass_scaling"]
    tau = num["dt_safety"] * math.sqrt(_ratio(m_min, k_max))
    f = raw["fault"]
    slip = max(raw["snapshots"]["throws"]) / math.sin(math.radians(f["dip"]))
    dem_steps = _ratio(num["settle_max_time"], tau) + _ratio(slip, f["rate"] * tau) + _ratio(0.5 * f["ramp_time"], tau)
    n_throws = len(raw["snapshots"]["throws"]) + 1
    w, h = raw["grid"]["window"], raw["grid"]["spacing"]
    cells = _nodes(w["x_max"] - w["x_min"], h) * _nodes(w["z_max"] - w["z_min"], h)
    grid_points = cells * n_throws
    # DEM: per disc ~32 doubles of state plus neighbour_capacity contact slots of ~4 words,
    # plus the saved snapshots (x, z, vx, vz, broken) on the host.
    memory = {
        "dem": particles * (8.0 * 32 + 32.0 * num["neighbour_capacity"] + 40.0 * n_throws),
        # strain/rockphys: ~12 float64 fields per cell and throw
        "grid": grid_points * 12 * 8.0,
    }
    seismic_points = seismic_samples = 0.0
    if "acquisition" in raw and "shots" in raw["outputs"]:
        a = raw["acquisition"]
        dx = a["dx"]
        npml = -(-a["absorbing_width"] // dx)  # ceil, in floats (no overflow)
        top = a["space_order"] if a["top"] == "free_surface" else npml
        nx = _nodes(w["x_max"] - w["x_min"], dx) + 2 * npml
        nz = _nodes(w["z_max"] - w["z_min"], dx) + npml + top
        seismic_points = nx * nz
        vmax = 1.25 * max(m["vp0"] for m in mats)
        if raw["rockphys"]["fill_above_surface"] == "water":
            vmax = max(vmax, 1500.0)
        seismic_samples = _nodes(a["record_length"], 0.42 * dx / vmax)
        s, r = a["shots"], a["receivers"]
        n_rec = _nodes(r["last"] - r["first"], r["spacing"])
        fields = 40 if a["physics"] == "elastic" else 16  # wavefields, 2 time levels, C-PML memory, model
        traces = s["count"] * len(a["components"]) * n_rec * seismic_samples * 4.0
        memory["seismic"] = seismic_points * fields * 4.0 + traces * 2 + n_rec * seismic_samples * 4.0 * 3
    return SizeEstimate(particles, dem_steps, tau, grid_points, seismic_points, seismic_samples, memory)


def check_sizes(raw: dict[str, Any]) -> SizeEstimate:
    """Refuse a scene whose estimated work exceeds the limits.

    Limits: :data:`MEMORY_LIMIT_ENV` (GB, default 64) on every stage's estimated memory and
    :data:`STEPS_LIMIT_ENV` (default 1e9) on the DEM time steps; the wall displacement per
    step must stay below :data:`MAX_SLIP_PER_STEP` of the smallest radius (else a loading
    rate so fast that the walls pass through discs, or a single step covers the throw), and
    the loading ramp may not cover more than the run's whole slip.

    Raises
    ------
    ConfigError
        Naming the key that drives the size, the estimate and the limit.
    """
    est = estimate_sizes(raw)
    limit_gb = _limit(MEMORY_LIMIT_ENV, DEFAULT_MEMORY_LIMIT_GB)
    keys = {"dem": "particles.diameter_min", "grid": "grid.spacing", "seismic": "acquisition.dx"}
    counts = {
        "dem": f"~{est.particles:.3g} particles",
        "grid": f"~{est.grid_points:.3g} grid points (cells x throws)",
        "seismic": f"~{est.seismic_points:.3g} grid points x {est.seismic_samples:.3g} time samples",
    }
    for stage, nbytes in est.memory_bytes.items():
        _check(
            nbytes <= limit_gb * 1e9,
            keys[stage],
            f"the {stage} stage would need {counts[stage]}, about {nbytes / 1e9:.3g} GB of memory, above the "
            f"limit {limit_gb:g} GB (raise it with {MEMORY_LIMIT_ENV})",
        )
    f = raw["fault"]
    r_min = 0.5 * raw["particles"]["diameter_min"]
    per_step = f["rate"] * est.timestep
    _check(
        per_step <= MAX_SLIP_PER_STEP * r_min,
        "fault.rate",
        f"{f['rate']} m/s moves the walls {per_step:.3g} m per DEM time step ({est.timestep:.3g} s), more than "
        f"{MAX_SLIP_PER_STEP:g} of the smallest radius {r_min:g} m: the loading would not be quasi-static",
    )
    ramp_slip = 0.5 * f["rate"] * f["ramp_time"]
    total_slip = f["throw"] / math.sin(math.radians(f["dip"]))
    _check(
        ramp_slip <= total_slip,
        "fault.ramp_time",
        f"{f['ramp_time']} s at fault.rate {f['rate']} m/s ramps over {ramp_slip:.6g} m of slip, more than the "
        f"run's whole slip {total_slip:.6g} m (fault.throw {f['throw']} m)",
    )
    max_steps = _limit(STEPS_LIMIT_ENV, DEFAULT_STEPS_LIMIT)
    settle_steps = _ratio(raw["numerics"]["settle_max_time"], est.timestep)
    _check(
        est.dem_steps <= max_steps,
        "numerics.settle_max_time" if settle_steps > 0.5 * est.dem_steps else "fault.throw",
        f"the DEM needs about {est.dem_steps:.3g} time steps (settle_max_time {raw['numerics']['settle_max_time']} s "
        f"and slip {max(raw['snapshots']['throws'])} m at {f['rate']} m/s, with tau ~ {est.timestep:.3g} s from "
        f"particles.diameter_min {raw['particles']['diameter_min']} m, the stiffest material and "
        f"numerics.dt_safety), above the limit {max_steps:.3g} (raise it with {STEPS_LIMIT_ENV})",
    )
    return est


STIFFNESS_KEYS = ("stiffness_repulsion", "stiffness_attraction", "stiffness_tangential")


def _check_material_form(name: str, m: dict[str, Any], calibration: dict[str, Any]) -> None:
    """A material gives its three stiffnesses, or rock properties (both only once calibrated)."""
    given = [k for k in STIFFNESS_KEYS if k in m]
    key = f"materials.{name}"
    rock = m.get("rock_properties")
    if rock is None:
        missing = [k for k in STIFFNESS_KEYS if k not in m]
        _check(not missing, f"{key}.{missing[0] if missing else ''}", "is required (or give rock_properties)")
        return
    _check(
        "tensile_strength" in rock or "cohesion" in rock,
        f"{key}.rock_properties",
        "needs tensile_strength or cohesion besides youngs_modulus",
    )
    _check(
        not ("tensile_strength" in rock and "cohesion" in rock),
        f"{key}.rock_properties",
        "give tensile_strength or cohesion, not both (one bond strength is derived)",
    )
    if given:
        _check(
            name in calibration,
            f"{key}.{given[0]}",
            "give either the stiffnesses or rock_properties (both only in a scene the rock laboratory resolved)",
        )


def _build(raw: dict[str, Any]) -> Scene:
    names = list(raw["materials"])
    materials = {n: Material(name=n, **{**dict.fromkeys(STIFFNESS_KEYS), **m}) for n, m in raw["materials"].items()}
    layers = []
    bottom = 0.0
    for layer in raw["layers"]:
        layers.append(Layer(layer["material"], names.index(layer["material"]), bottom, float(layer["top"])))
        bottom = float(layer["top"])
    acquisition = None
    if "acquisition" in raw:
        a = raw["acquisition"]
        s, r = a["shots"], a["receivers"]
        shots = (
            (s["first"],) if s["count"] == 1 else tuple(float(x) for x in _linspace(s["first"], s["last"], s["count"]))
        )
        n_rec = int(math.floor((r["last"] - r["first"]) / r["spacing"] + 1e-9)) + 1
        receivers = tuple(r["first"] + i * r["spacing"] for i in range(n_rec))
        acquisition = Acquisition(
            shot_x=shots,
            source_depth=a["source_depth"],
            receiver_x=receivers,
            receiver_depth=r["depth"],
            peak_frequency=a["peak_frequency"],
            record_length=a["record_length"],
            components=tuple(a["components"]),
            physics=a["physics"],
            dx=a["dx"],
            space_order=a["space_order"],
            min_points_per_wavelength=a["min_points_per_wavelength"],
            absorbing_width=a["absorbing_width"],
            top=a["top"],
            realizations_per_process=a["realizations_per_process"],
        )
    rp = raw["rockphys"]
    ens = raw["ensemble"]
    return Scene(
        name=raw["name"],
        description=raw["description"],
        domain=Domain(**raw["domain"]),
        particles=Particles(**raw["particles"]),
        materials=materials,
        layers=tuple(layers),
        fault=Fault(**raw["fault"]),
        snapshots=Snapshots(_snapshot_throws(raw)),
        dem=Dem(**raw["dem"]),
        numerics=Numerics(**raw["numerics"]),
        grid=Grid(**{**raw["grid"], "window": Window(**raw["grid"]["window"])}),
        rockphys=RockPhys(
            rp["vp_law"],
            rp["density_law"],
            rp["gardner"]["a"],
            rp["gardner"]["b"],
            rp["fill_above_surface"],
            rp["min_volume_ratio"],
        ),
        acquisition=acquisition,
        realizations=Realizations(tuple(raw["realizations"]["seeds"])),
        ensemble=Ensemble(
            tuple(ens["quantiles"]),
            ens["fault_zone_threshold"]["max_shear_strain"],
            ens["fault_zone_threshold"]["volumetric_strain"],
        ),
        outputs=tuple(p for p in PRODUCTS if p in raw["outputs"]),
        image=Image(**raw["image"]),
        raw=raw,
    )


def _snapshot_throws(raw: dict[str, Any]) -> tuple[float, ...]:
    """The saved throws: ``snapshots.throws``, ending at ``fault.throw`` (the end of the run)."""
    throws = tuple(float(t) for t in raw["snapshots"]["throws"])
    end = float(raw["fault"]["throw"])
    return throws if throws[-1] >= end else (*throws, end)


def _linspace(first: float, last: float, count: int) -> list[float]:
    return [first + (last - first) * i / (count - 1) for i in range(count)]


def scene_from_dict(data: dict[str, Any], source: str = "<dict>") -> Scene:
    """Validate a scene given as a plain mapping and build it.

    Parameters
    ----------
    data : dict
        The scene, as read from YAML. It is not modified.
    source : str
        Name used in error messages (usually the file name).

    Raises
    ------
    ConfigError
        One line naming ``source`` and the offending key path.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: <scene>: expected a mapping, got {type(data).__name__}")
    raw = copy.deepcopy(data)
    try:
        _check_finite(raw)
        _schema_errors(raw)
        _semantic_checks(raw)
        _geometry_checks(raw)
        check_sizes(raw)
        return _build(raw)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def read_yaml_file(path: str | Path, what: str) -> Any:
    """Read a user's YAML file (a scene, a study); ConfigError in one line if it cannot be."""
    try:
        return read_yaml(path)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what}: {exc.strerror}") from None
    except SceneTextError as exc:
        raise ConfigError(f"{path}: cannot read {what}: {exc}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {yaml_error_line(exc)}") from None


def read_validated_yaml(path: str | Path, schema_path: str | Path, what: str) -> Any:
    """Read a user's YAML file and validate it against a JSON schema (no defaults filled).

    Raises
    ------
    ConfigError
        ``<path>: <key>: <message>`` for the first error in key order, or the reading error.
    """
    raw = read_yaml_file(path, what)
    schema = read_yaml(schema_path)
    errors = sorted(jsonschema.Draft202012Validator(schema).iter_errors(raw), key=lambda e: list(e.path))
    if errors:
        where = ".".join(str(p) for p in errors[0].absolute_path) or f"<{what}>"
        raise ConfigError(f"{path}: {where}: {errors[0].message}")
    return raw


def yaml_error_line(exc: yaml.YAMLError) -> str:
    """One line describing a YAML error (problem and position)."""
    problem = getattr(exc, "problem", None)
    mark = getattr(exc, "problem_mark", None)
    if problem and mark is not None:
        return f"{problem} (line {mark.line + 1}, column {mark.column + 1})"
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return "; ".join(lines[:2]) if lines else type(exc).__name__


def load_scene(path: str | Path) -> Scene:
    """Read, validate and build the scene in YAML file ``path``."""
    return scene_from_dict(read_yaml_file(path, "scene"), source=str(path))


def workflow_scene(config: dict[str, Any], configfiles: Sequence[str | Path] = ()) -> Scene:
    """The workflow's scene for a Snakefile; a refusal is one line on stderr and exit code 2.

    Snakemake turns an exception in a Snakefile into a multi-line traceback and exit 1;
    ``SystemExit(2)`` it passes on as it is. With ``configfiles`` (``workflow.configfiles``)
    the last file is re-read with the strict loader (UTF-8, duplicate keys refused);
    otherwise the ``config`` mapping is used (YAML 1.1 strings such as ``"7.8e9"`` read as
    floats).
    """
    try:
        if configfiles:
            return load_scene(configfiles[-1])
        return scene_from_dict(coerce_yaml11_floats(copy.deepcopy(config)), source="config")
    except ConfigError as exc:
        print(f"faultdem: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
