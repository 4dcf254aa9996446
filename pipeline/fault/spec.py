"""What dem.nc holds (docs/contracts.md): the one specification its readers check against.

A module of its own so that readers need not import the DEM engine (Warp) to read it.
"""

from __future__ import annotations

from pipeline.io import VarSpec

_TP = ("throw", "particle")
#: Variable name -> units, dimensions, NaN policy of dem.nc as the fault stage writes it.
FILE_SPEC = {
    "throw": VarSpec("m", ("throw",)),
    "x": VarSpec("m", _TP),
    "z": VarSpec("m", _TP),
    "vx": VarSpec("m s-1", _TP),
    "vz": VarSpec("m s-1", _TP),
    "broken_bonds": VarSpec(None, _TP),
    "broken_bonds_total": VarSpec(None, ("throw",)),
    "radius": VarSpec("m", ("particle",)),
    "mass": VarSpec("kg m-1", ("particle",)),
    "material": VarSpec(None, ("particle",)),
    "layer": VarSpec(None, ("particle",)),
    "z_initial": VarSpec("m", ("particle",)),
}
