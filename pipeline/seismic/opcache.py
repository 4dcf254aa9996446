"""On-disk cache of built Devito Operators, shared by the processes of one user.

Building a solver's Operator (lowering the symbolic equations to C) costs seconds of CPU in
every new process, several times the Operator's own run time on the default scene; Devito's
JIT cache only spares the C compilation. A built Operator pickles together with its fields
(Devito carries the compiled shared object in the pickle), so a later process with the same
defining parameters loads it instead of building it.

The key is a hash of everything that shapes the generated code: the solver's parameters
(physics, grid layout, space order, time steps, receivers, components, source, language,
C-PML layout, image-table size), the Devito version, its compiler/platform settings and the
source of the modules that write the equations and the entries (so an edited equation never
meets a stale Operator). Entries are written to a temporary file and renamed (atomic on
POSIX); a file that cannot be read is logged and rebuilt.

An entry holds what running the Operator needs, not what building it needed: the Operator's
IET (its lowered loop nests and stencil expressions, the input of code generation) is left
out once the properties that running reads from it are computed (:func:`run_only_state`),
and so are the Functions' data (the solver zero-fills every Function and writes every value
a run reads before it runs: :meth:`pipeline.seismic.operators.FieldSet.allocate`).
Unpickling rebuilds every SymPy expression the entry holds, and each Function unpickled with
its data allocates it there, which clears SymPy's cache between the Functions: the IET and
the data were about half of an entry's load time on the default scene (the rest: rebuilding
the Functions, their dimensions and the sparse points' conditions).
"""

from __future__ import annotations

import copyreg
import gc
import hashlib
import json
import logging
import os
import pickle
import tempfile
import time
from pathlib import Path
from typing import Any

log = logging.getLogger("pipeline.seismic")

__all__ = ["CACHE_ENV", "RUN_PROPERTIES", "OperatorCache", "run_only_state"]

#: Environment variable naming the cache directory; ``off`` disables the cache.
CACHE_ENV = "FAULTDEM_OPERATOR_CACHE"

_SOURCES = ("operators.py", "solver.py", "opcache.py")


def _source_digest() -> str:
    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for name in _SOURCES:
        h.update((here / name).read_bytes())
    return h.hexdigest()


#: The Operator's cached properties that ``Operator.arguments`` (run time) computes, two of
#: them (``dimensions``, ``npthreads``) from the IET; an entry leaves the IET out only when
#: the Operator holds them all (cached in its ``__dict__``, they are pickled with it).
RUN_PROPERTIES = (
    "dimensions",
    "npthreads",
    "nthreads",
    "threads_info",
    "input",
    "objects",
    "transients",
    "reads",
    "writes",
    "_known_arguments",
    "_access_modes",
)


def run_only_state(operator) -> dict:
    """The pickled state of a compiled Operator, without its IET when running can do without it.

    Devito's own state (``Operator.__getstate__``: the compiled shared object included), with
    ``body`` None once every :data:`RUN_PROPERTIES` is cached on the Operator (the solver
    prepares its arguments before storing it); otherwise the whole state. An Operator
    loaded from it runs (``arguments``, ``cfunction``, ``apply``) but cannot generate code
    again; the generated C source stays in its cached ``ccode``.
    """
    state = operator.__getstate__()
    if all(name in operator.__dict__ for name in RUN_PROPERTIES) and state.get("binary") is not None:
        state["body"] = None
    return state


def _unevaluated(cls: type, args: tuple) -> Any:
    """Rebuild a SymPy relation from its arguments as it was stored, without evaluating it."""
    return cls(*args, evaluate=False)


class _EntryPickler(pickle.Pickler):
    """Pickles Devito Operators with :func:`run_only_state`, Devito Functions without data,
    and SymPy relations to be rebuilt unevaluated.

    SymPy pickles an expression as its constructor and arguments, so unpickling a relation
    (the sparse points' bounds conditions) evaluates it again: asks the assumptions system
    whether it holds, half of an entry's load time on the default scene. A relation that was
    stored is one that evaluated to itself; rebuilt with ``evaluate=False`` it is the same
    expression (same class and arguments, so equal and of equal hash).
    """

    def __init__(self, file: Any, protocol: int) -> None:
        super().__init__(file, protocol=protocol)
        self.protocol_number = protocol

    def reducer_override(self, obj: Any) -> Any:
        from devito import Operator
        from sympy import Basic
        from sympy.core.relational import Relational

        if isinstance(obj, Relational) and type(obj).__reduce_ex__ is Basic.__reduce_ex__:
            return (_unevaluated, (type(obj), obj.args))
        if isinstance(obj, Operator):
            # what default pickling does with Operator.__getnewargs_ex__ and __getstate__
            return (copyreg.__newobj_ex__, (type(obj), *obj.__getnewargs_ex__()), run_only_state(obj))
        if getattr(type(obj), "is_DiscreteFunction", False) is True:
            # Devito rebuilds a Function from its constructor's arguments, the data among them
            # as ``initializer``; without it the Function allocates on first use
            reduced = obj.__reduce_ex__(self.protocol_number)
            try:
                rebuild, (target, args, kwargs), *rest = reduced
            except (TypeError, ValueError):
                return NotImplemented
            if not isinstance(kwargs, dict) or "initializer" not in kwargs:
                return NotImplemented
            return (rebuild, (target, args, {**kwargs, "initializer": None}), *rest)
        return NotImplemented


class OperatorCache:
    """A directory of pickled ``(FieldSet, Operator)`` pairs keyed by their defining parameters.

    The pairs come back without the Functions' data: their owner fills it before a run.

    Parameters
    ----------
    directory : str or Path
        Where the entries live; created (mode 0700) on first store.
    """

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)

    @classmethod
    def default(cls) -> OperatorCache | None:
        """The cache named by ``FAULTDEM_OPERATOR_CACHE``, else one per user in the temp dir.

        Returns None when the variable is ``off`` (or empty).
        """
        value = os.environ.get(CACHE_ENV)
        if value is not None and value.strip().lower() in ("", "off", "0", "false", "no"):
            return None
        if value:
            return cls(value)
        uid = os.getuid() if hasattr(os, "getuid") else 0
        return cls(Path(tempfile.gettempdir()) / f"faultdem-operators-uid{uid}")

    @staticmethod
    def key(params: dict[str, Any]) -> str:
        """Hash of the defining parameters, the Devito version and settings, and the equations' source."""
        import devito
        from devito import configuration

        settings = {k: str(configuration[k]) for k in ("compiler", "platform", "opt", "language")}
        blob = json.dumps(
            {"params": params, "devito": devito.__version__, "settings": settings, "source": _source_digest()},
            sort_keys=True,
            default=str,
        )
        return hashlib.sha256(blob.encode()).hexdigest()[:32]

    def _path(self, key: str) -> Path:
        return self.directory / f"{key}.pkl"

    def _trusted(self) -> bool:
        # a pickle runs code when loaded: only read a directory that is ours and not
        # writable by others
        try:
            st = self.directory.stat()
        except FileNotFoundError:
            return False
        own = not hasattr(os, "getuid") or st.st_uid == os.getuid()
        if not own or st.st_mode & 0o022:
            log.warning("operator cache %s is not private to this user: not used", self.directory)
            return False
        return True

    def load(self, key: str) -> tuple[Any, float] | None:
        """The cached object and its load time [s], or None (absent or unreadable)."""
        path = self._path(key)
        if not self._trusted() or not path.is_file():
            return None
        start = time.perf_counter()
        collecting = gc.isenabled()
        gc.disable()  # the load makes some 1e5 objects, none garbage: spare the collector's passes
        try:
            with open(path, "rb") as fh:
                obj = pickle.load(fh)
        except Exception as exc:  # corrupt or written by an incompatible version: rebuild
            log.warning("operator cache entry %s unreadable (%s): rebuilding it", path.name, exc)
            return None
        finally:
            if collecting:
                gc.enable()
        return obj, time.perf_counter() - start

    def store(self, key: str, obj: Any) -> float:
        """Write an entry atomically; return the time taken [s] (0 when it could not be written)."""
        start = time.perf_counter()
        try:
            self.directory.mkdir(mode=0o700, parents=True, exist_ok=True)
            if not self._trusted():
                return 0.0
            fd, tmp = tempfile.mkstemp(dir=self.directory, prefix=f".{key}.", suffix=".tmp")
            try:
                with os.fdopen(fd, "wb") as fh:
                    _EntryPickler(fh, pickle.HIGHEST_PROTOCOL).dump(obj)
                os.replace(tmp, self._path(key))
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise
        except (OSError, pickle.PicklingError, TypeError, AttributeError) as exc:
            log.warning("operator cache %s: entry not written (%s)", self.directory, exc)
            return 0.0
        return time.perf_counter() - start
