"""``python -m pipeline.validate --scene S.yaml``: check a scene and print its summary."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from pipeline.cli import stage_entry
from pipeline.config import load_scene


def _run(args: argparse.Namespace) -> None:
    scene = load_scene(args.scene)
    print(f"{args.scene}: scene '{scene.name}' is valid; {len(scene.realizations.seeds)} realization(s); "
          f"outputs: {', '.join(scene.outputs)}")


def main(argv: Sequence[str] | None = None) -> int:
    """Validate a scene file; exit 2 with the offending key path if it is refused."""
    parser = argparse.ArgumentParser(prog="pipeline.validate", description=__doc__)
    parser.add_argument("--scene", required=True, help="scene YAML file")
    return stage_entry(_run, parser, argv)


if __name__ == "__main__":
    raise SystemExit(main())
