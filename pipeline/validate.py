"""``python -m pipeline.validate``: check a scene, print its summary, optionally write it resolved.

``--scene S.yaml`` checks a file; ``--scene-text TEXT`` checks YAML given inline (the
Snakemake `scene` rule passes the workflow's config this way). ``--write OUT`` writes the
resolved scene (defaults filled) atomically, for the stages to read.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import yaml

from pipeline.cli import OUTPUT_FILE_ARGUMENTS, stage_entry
from pipeline.config import ConfigError, load_scene, parse_yaml_text, scene_from_dict, yaml_error_line
from pipeline.io import atomic_write_text


def _run(args: argparse.Namespace) -> None:
    if args.scene is not None:
        scene = load_scene(args.scene)
        source = args.scene
    else:
        try:
            data = parse_yaml_text(args.scene_text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"--scene-text: not valid YAML: {yaml_error_line(exc)}") from None
        scene = scene_from_dict(data, source="--scene-text")
        source = "--scene-text"
    if args.write is not None:
        if scene.uncalibrated_materials:  # materials stated as rock properties: derive their stiffnesses
            from pipeline.calibrate.inversion import resolve_scene

            scene = resolve_scene(scene, cache_dir=Path(args.write).parent / "calibration")
        atomic_write_text(args.write, f"# resolved scene '{scene.name}' sha256 {scene.sha256}\n" + scene.to_yaml())
    print(
        f"{source}: scene '{scene.name}' is valid; {len(scene.realizations.seeds)} realization(s); "
        f"outputs: {', '.join(scene.outputs)}"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Validate a scene; exit 2 with the offending key path if it is refused."""
    parser = argparse.ArgumentParser(prog="pipeline.validate", description=__doc__)
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--scene", help="scene YAML file")
    source.add_argument("--scene-text", help="scene as inline YAML text")
    parser.add_argument("--write", help="write the resolved scene to this YAML file")
    parser.set_defaults(**{OUTPUT_FILE_ARGUMENTS: ("write",)})
    return stage_entry(_run, parser, argv)


if __name__ == "__main__":
    raise SystemExit(main())
