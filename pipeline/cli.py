"""Shared command-line behaviour of the stage entry points.

Bad input (a scene that fails validation, an unusable input file) ends a stage with one
line on stderr naming the file and key or variable, exit code 2, and nothing written.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence

from pipeline.config import ConfigError
from pipeline.io import InputError

EXIT_BAD_INPUT = 2


class StageError(RuntimeError):
    """A run that failed for a physical or numerical reason (blow-up, overflow ...)."""


def stage_entry(
    run: Callable[[argparse.Namespace], object],
    parser: argparse.ArgumentParser,
    argv: Sequence[str] | None = None,
) -> int:
    """Parse ``argv``, call ``run(args)`` and map known failures to exit codes.

    Returns 0 on success, 2 on bad input (ConfigError, InputError), 1 on a failed run
    (StageError); each failure prints one line ``<prog>: error: <reason>`` on stderr.
    """
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format=f"{parser.prog}: %(message)s")
    try:
        run(args)
    except (ConfigError, InputError) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except StageError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 1
    return 0


def stage_parser(stage: str, description: str) -> argparse.ArgumentParser:
    """An argument parser with the options every stage takes (--scene, --out)."""
    parser = argparse.ArgumentParser(prog=f"pipeline.{stage}", description=description)
    parser.add_argument("--scene", required=True, help="scene YAML file")
    parser.add_argument("--out", required=True, help="output NetCDF file")
    return parser
