"""``python -m pipeline.validate``: check a scene, print its summary, optionally write it resolved.

``--scene S.yaml`` checks a file; ``--scene-text TEXT`` checks YAML given inline.
``--write OUT`` writes the
resolved scene (defaults filled) atomically, for the stages to read.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import yaml

from pipeline.cli import stage_entry
from pipeline.config import ConfigError, SceneLoader, load_scene, scene_from_dict
from pipeline.io import publish
from pipeline.stages import resolved_scene_text


def _run(args: argparse.Namespace) -> None:
    if args.scene is not None:
        scene = load_scene(args.scene)
        source = args.scene
    else:
        try:
            data = yaml.load(args.scene_text, Loader=SceneLoader)  # noqa: S506 - SafeLoader subclass
        except yaml.YAMLError as exc:
            raise ConfigError(f"--scene-text: not valid YAML: {str(exc).splitlines()[0]}") from None
        scene = scene_from_dict(data, source="--scene-text")
        source = "--scene-text"
    if args.write is not None:
        out = Path(args.write)
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", dir=out.parent)
        with os.fdopen(fd, "w") as fh:
            fh.write(resolved_scene_text(scene))
        publish(tmp, out)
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
    return stage_entry(_run, parser, argv)


if __name__ == "__main__":
    raise SystemExit(main())
