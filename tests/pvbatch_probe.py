"""Open a .pvd with real ParaView and report what it sees, as JSON.

Run with ParaView's batch interpreter (not the project's venv):

    pvbatch tests/pvbatch_probe.py SERIES.pvd OUT.json

OUT.json gets ``{"version", "reader", "timesteps", "frames": [...]}`` with, for each
time step (read with ``UpdatePipeline(time)``), ``time``, ``data_time``, ``points``,
``cells``, ``cell_types``, ``coordinates`` and ``arrays: {name: {"components",
"type", "values"}}``. Floats go through JSON's repr, so values are exact. The JSON
goes to a file because pvbatch may print its own messages on stdout.
"""

import json
import sys

from paraview import servermanager
from paraview.simple import GetParaViewVersion, OpenDataFile
from vtkmodules.util.numpy_support import vtk_to_numpy


def describe(source, time):
    """What ParaView holds at `time`: counts from its data information, arrays
    (type, components, every value) from the dataset fetched to the client."""
    source.UpdatePipeline(time)
    info = source.GetDataInformation()
    grid = servermanager.Fetch(source)
    point_data = grid.GetPointData()
    arrays = {}
    for i in range(point_data.GetNumberOfArrays()):
        a = point_data.GetArray(i)
        arrays[a.GetName()] = {
            "components": a.GetNumberOfComponents(),
            "type": a.GetDataTypeAsString(),
            "values": vtk_to_numpy(a).tolist(),
        }
    return {
        "time": time,
        "data_time": grid.GetInformation().Get(grid.DATA_TIME_STEP()),
        "points": info.GetNumberOfPoints(),
        "cells": info.GetNumberOfCells(),
        "cell_types": sorted({grid.GetCellType(i) for i in range(grid.GetNumberOfCells())}),
        "coordinates": vtk_to_numpy(grid.GetPoints().GetData()).tolist(),
        "arrays": arrays,
    }


def main(pvd, out):
    reader = OpenDataFile(pvd)
    if reader is None:
        raise SystemExit(f"ParaView found no reader for {pvd}")
    times = [float(t) for t in reader.TimestepValues]
    report = {
        "version": "{0.major}.{0.minor}".format(GetParaViewVersion()),
        "reader": reader.GetXMLName(),
        "timesteps": times,
        "frames": [describe(reader, t) for t in times],
    }
    with open(out, "w") as f:
        json.dump(report, f)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
