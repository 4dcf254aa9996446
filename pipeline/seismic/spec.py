"""What shots.nc holds (docs/contracts.md): the one specification its readers check against.

A module of its own so that readers need not import Devito to read it.
"""

from __future__ import annotations

from pipeline.io import VarSpec

#: Variable name -> units, dimensions, NaN policy of shots.nc as the seismic stage writes it.
FILE_SPEC = {
    "traces": VarSpec(None, ("shot", "component", "receiver", "time")),
    "receiver_x": VarSpec("m", ("receiver",)),
    "source_x": VarSpec("m", ("shot",)),
    "time": VarSpec("s", ("time",)),
}
