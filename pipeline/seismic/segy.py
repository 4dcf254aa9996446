"""SEG-Y export of shot gathers with segyio (one file per shot and component).

Trace headers (SEG-Y rev 1): ``FieldRecord`` shot number (1-based), ``TraceNumber`` and
``TRACE_SEQUENCE_FILE`` receiver number (1-based), ``SourceX``/``GroupX`` and ``CDP_X`` the
x coordinates and ``SourceY``/``GroupY`` = 0, all multiplied by 100 with
``SourceGroupScalar = -100`` (centimetre precision); ``offset`` = receiver x - source x in
whole metres (the scalar does not apply to it); ``SourceDepth`` = source depth and
``ReceiverGroupElevation`` = -receiver depth (both x 100, ``ElevationScalar = -100``;
depths below the initial free surface); ``TRACE_SAMPLE_INTERVAL`` in microseconds,
``TRACE_SAMPLE_COUNT``; binary header ``Interval``, ``Samples``, ``Format = 5`` (IEEE float),
``Traces`` data traces per shot and no auxiliary ones, ``MeasurementSystem = 1`` (metres), and
the revision fields of SEG-Y rev 1 (bytes 3501-3502 = 0x0100, fixed trace length flag 1, no
extended textual headers); the textual header ends with the rev 1 lines C39 ``SEG Y REV1``
and C40 ``END TEXTUAL HEADER``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import segyio
import xarray as xr

__all__ = ["COORD_SCALAR", "SEGY_REVISION", "write_segy", "segy_paths"]

#: SEG-Y coordinate and elevation scalar: negative = divide by its magnitude.
COORD_SCALAR = -100
#: The SEG-Y revision the files follow (major, minor): binary header bytes 3501 and 3502.
SEGY_REVISION = (1, 0)


def segy_paths(ds: xr.Dataset, folder: str | Path) -> list[Path]:
    """File names ``shot_<k>_<component>.sgy`` that :func:`write_segy` writes."""
    folder = Path(folder)
    return [folder / f"shot_{int(k):03d}_{comp}.sgy" for k in ds["shot"].values for comp in ds["component"].values]


def write_segy(ds: xr.Dataset | str | Path, folder: str | Path) -> list[Path]:
    """Write every shot gather of a ``shots.nc`` dataset as SEG-Y.

    Parameters
    ----------
    ds : xarray.Dataset or path
        The seismic stage's dataset.
    folder : str or Path
        Output folder (created).

    Returns
    -------
    list of Path
        Files written.

    Raises
    ------
    ValueError
        If the sample interval is not a whole number of microseconds.
    """
    if not isinstance(ds, xr.Dataset):
        from pipeline.io import read_dataset

        ds = read_dataset(ds)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    t = ds["time"].values
    dt_us = float(t[1] - t[0]) * 1e6
    if abs(dt_us - round(dt_us)) > 1e-3 or round(dt_us) < 1:
        raise ValueError(f"sample interval {dt_us:g} us is not a whole number of microseconds")
    dt_us = int(round(dt_us))
    nrec, nt = ds.sizes["receiver"], ds.sizes["time"]
    rx = ds["receiver_x"].values
    rd = ds["receiver_depth"].values
    scale = -COORD_SCALAR
    written = []
    paths = iter(segy_paths(ds, folder))
    for k in range(ds.sizes["shot"]):
        sx = float(ds["source_x"].values[k])
        sd = float(ds["source_depth"].values[k])
        for c, comp in enumerate(ds["component"].values):
            path = next(paths)
            spec = segyio.spec()
            spec.format = 5
            spec.samples = np.arange(nt) * dt_us / 1000.0
            spec.tracecount = nrec
            spec.sorting = None
            tmp = path.with_suffix(".sgy.part")
            with segyio.create(str(tmp), spec) as f:
                text = {
                    1: f"pipeline.seismic shot {k} component {comp}",
                    2: f"physics {ds.attrs.get('physics')} space order {ds.attrs.get('space_order')} "
                    f"dx {ds.attrs.get('dx')} m",
                    3: f"source x {sx:.2f} m depth {sd:.2f} m; coordinates x{scale} scalar {COORD_SCALAR}",
                    4: "depths below the initial free surface; offsets in whole metres",
                    39: f"SEG Y REV{SEGY_REVISION[0]}",
                    40: "END TEXTUAL HEADER",
                }
                f.text[0] = segyio.tools.create_text_header(text)
                f.bin.update(
                    {
                        segyio.BinField.Interval: dt_us,
                        segyio.BinField.Samples: nt,
                        segyio.BinField.Format: 5,
                        segyio.BinField.Traces: nrec,
                        segyio.BinField.AuxTraces: 0,
                        segyio.BinField.MeasurementSystem: 1,
                        segyio.BinField.SEGYRevision: SEGY_REVISION[0],
                        segyio.BinField.SEGYRevisionMinor: SEGY_REVISION[1],
                        segyio.BinField.TraceFlag: 1,
                        segyio.BinField.ExtendedHeaders: 0,
                    }
                )
                data = np.asarray(ds["traces"].values[k, c], dtype=np.float32)
                for i in range(nrec):
                    f.header[i] = {
                        segyio.TraceField.TRACE_SEQUENCE_LINE: i + 1,
                        segyio.TraceField.TRACE_SEQUENCE_FILE: i + 1,
                        segyio.TraceField.FieldRecord: k + 1,
                        segyio.TraceField.TraceNumber: i + 1,
                        segyio.TraceField.EnergySourcePoint: k + 1,
                        segyio.TraceField.CDP: i + 1,
                        segyio.TraceField.TraceIdentificationCode: 1,
                        segyio.TraceField.offset: int(round(rx[i] - sx)),
                        segyio.TraceField.ReceiverGroupElevation: int(round(-rd[i] * scale)),
                        segyio.TraceField.SourceDepth: int(round(sd * scale)),
                        segyio.TraceField.ElevationScalar: COORD_SCALAR,
                        segyio.TraceField.SourceGroupScalar: COORD_SCALAR,
                        segyio.TraceField.SourceX: int(round(sx * scale)),
                        segyio.TraceField.SourceY: 0,
                        segyio.TraceField.GroupX: int(round(rx[i] * scale)),
                        segyio.TraceField.GroupY: 0,
                        segyio.TraceField.CDP_X: int(round(0.5 * (sx + rx[i]) * scale)),
                        segyio.TraceField.CDP_Y: 0,
                        segyio.TraceField.CoordinateUnits: 1,
                        segyio.TraceField.TRACE_SAMPLE_COUNT: nt,
                        segyio.TraceField.TRACE_SAMPLE_INTERVAL: dt_us,
                    }
                    f.trace[i] = data[i]
            tmp.replace(path)
            written.append(path)
    return written
