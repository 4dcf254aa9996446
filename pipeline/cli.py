"""Shared command-line behaviour of the stage entry points.

Exit codes of every stage (``python -m pipeline.<stage>``):

- 0: done;
- 1: the run failed for a physical or numerical reason (:class:`StageError`);
- 2: bad input (a scene that fails validation, an unusable input file, an ``--out`` that
  cannot be a file): one line on stderr naming the file and key or variable, before any
  work, nothing written;
- 3: an output could not be written (disk full, file-size limit, read-only or
  write-protected folder): one line naming the file and the reason, nothing half-written;
- 128 + N: stopped by signal N (SIGINT 130, SIGHUP 129, SIGTERM 143): temporary files are
  removed as on Ctrl-C.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys
from collections.abc import Callable, Iterator, Sequence

from pipeline.config import ConfigError
from pipeline.io import InputError, OutputError, check_output_path, describe_os_error

EXIT_RUN_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_OUTPUT_FAILED = 3
#: Parser default naming the arguments that are output *files* (checked before the run).
OUTPUT_FILE_ARGUMENTS = "output_file_arguments"
#: Signals handled like Ctrl-C: the stage unwinds, removing its temporary files.
INTERRUPT_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


class StageError(RuntimeError):
    """A run that failed for a physical or numerical reason (blow-up, overflow ...)."""


class StageInterrupted(KeyboardInterrupt):
    """A stage stopped by a signal; ``signum`` says which."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _raise_interrupt(signum: int, frame: object) -> None:
    raise StageInterrupted(signum)


@contextlib.contextmanager
def interrupt_handlers() -> Iterator[None]:
    """Handle SIGTERM and SIGHUP like SIGINT (an exception that unwinds and cleans up).

    Also ignores SIGXFSZ, so that a file-size limit makes the write fail with EFBIG (and a
    one-line message) instead of killing the process with a half-written temporary file.
    """
    previous: dict[int, object] = {}
    for name in INTERRUPT_SIGNALS:
        sig = getattr(signal, name, None)
        if sig is not None:
            previous[sig] = signal.signal(sig, _raise_interrupt)
    if hasattr(signal, "SIGXFSZ"):
        previous[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def configure_logging(prog: str) -> None:
    """The stage's own INFO messages on stderr; other libraries' messages from WARNING up."""
    logging.basicConfig(level=logging.WARNING, format=f"{prog}: %(message)s")
    logging.getLogger("pipeline").setLevel(logging.INFO)


def stage_entry(
    run: Callable[[argparse.Namespace], object],
    parser: argparse.ArgumentParser,
    argv: Sequence[str] | None = None,
) -> int:
    """Parse ``argv``, call ``run(args)`` and map known failures to exit codes.

    Returns 0 on success, 1 on a failed run (StageError), 2 on bad input (ConfigError,
    InputError, an ``--out`` that is a folder or in an unwritable folder, checked before
    ``run``), 3 when an output cannot be written (OutputError, OSError), 128 + N after
    signal N; each failure prints one line ``<prog>: error: <reason>`` on stderr.
    """
    args = parser.parse_args(argv)
    configure_logging(parser.prog)
    prog = parser.prog
    with interrupt_handlers():
        try:
            for dest in getattr(args, OUTPUT_FILE_ARGUMENTS, ()):
                value = getattr(args, dest, None)
                for path in [value] if isinstance(value, str) else value or ():  # one file, or a batch's
                    try:
                        check_output_path(path)
                    except OutputError as exc:
                        raise InputError(f"--{dest.replace('_', '-')} {exc}") from None
            run(args)
        except (ConfigError, InputError) as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except StageError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return EXIT_RUN_FAILED
        except OutputError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return EXIT_OUTPUT_FAILED
        except OSError as exc:
            where = f"{exc.filename}: " if exc.filename else ""
            print(f"{prog}: error: {where}{describe_os_error(exc)}", file=sys.stderr)
            return EXIT_OUTPUT_FAILED
        except MemoryError:
            print(f"{prog}: error: out of memory (see FAULTDEM_MAX_MEMORY_GB in the README)", file=sys.stderr)
            return EXIT_RUN_FAILED
        except KeyboardInterrupt as exc:
            signum = exc.signum if isinstance(exc, StageInterrupted) else signal.SIGINT
            print(f"{prog}: interrupted by {signal.Signals(signum).name}; nothing was written", file=sys.stderr)
            return 128 + int(signum)
    return 0


def stage_parser(stage: str, description: str) -> argparse.ArgumentParser:
    """An argument parser with the options every stage takes (--scene, --out)."""
    parser = argparse.ArgumentParser(prog=f"pipeline.{stage}", description=description)
    parser.add_argument("--scene", required=True, help="scene YAML file")
    parser.add_argument("--out", required=True, help="output NetCDF file")
    parser.set_defaults(**{OUTPUT_FILE_ARGUMENTS: ("out",)})
    return parser


def batch_parser(stage: str, description: str, inputs: str, outputs: str) -> argparse.ArgumentParser:
    """The parser of a stage's ``--batch`` entry: ``--scene``, then ``--input`` and ``--out`` lists.

    ``inputs`` and ``outputs`` name the files (``"packing.nc"``, ``"dem.nc"``) in the help;
    every ``--out`` is checked before the run, as a single run's is (:func:`stage_entry`).
    """
    parser = argparse.ArgumentParser(prog=f"pipeline.{stage} --batch", description=description)
    parser.add_argument("--scene", required=True, help="scene YAML file")
    parser.add_argument("--input", required=True, nargs="+", help=f"{inputs} files (one per realization)")
    parser.add_argument("--out", required=True, nargs="+", help=f"{outputs} files, in the order of --input")
    parser.set_defaults(**{OUTPUT_FILE_ARGUMENTS: ("out",)})
    return parser


def check_batch_files(input_paths: Sequence[object], out_paths: Sequence[object], inputs: str) -> None:
    """Refuse a batch whose ``--input`` and ``--out`` lists differ in length, are empty, or name an output twice.

    Raises
    ------
    ConfigError
        Naming the option; ``inputs`` says what the inputs are (``"packings"``).
    """
    from pathlib import Path

    if len(input_paths) != len(out_paths):
        raise ConfigError(f"--input names {len(input_paths)} {inputs} but --out {len(out_paths)} outputs")
    if not input_paths:
        raise ConfigError(f"--input: no {inputs} given")
    if len({Path(str(p)).resolve() for p in out_paths}) != len(out_paths):
        raise ConfigError("--out: the same output file is named twice")
