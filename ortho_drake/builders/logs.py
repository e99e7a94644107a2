"""Logging output ports with Drake's VectorLogSink, reading the logs back as arrays, and
writing them to a .npz file (the one writer every command uses)."""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.framework import Context, DiagramBuilder
from pydrake.systems.primitives import Multiplexer, VectorLogSink


@dataclass
class Loggers:
    """One VectorLogSink behind a C++ Multiplexer of the logged ports, and which columns of it
    belong to which name (one publish event per log period, however many signals)."""

    sink: VectorLogSink
    columns: dict[str, slice]


def add_loggers(builder: DiagramBuilder, ports: dict, period: float,
                name: str = "log") -> Loggers:
    """Logs each output port of ``ports`` (by name) every ``period`` s, through one Multiplexer
    and one VectorLogSink named ``name``."""
    sizes = [port.size() for port in ports.values()]
    mux = builder.AddNamedSystem(f"{name}_signals", Multiplexer(sizes))
    sink = builder.AddNamedSystem(name, VectorLogSink(sum(sizes), period))
    builder.Connect(mux.get_output_port(), sink.get_input_port())
    columns, start = {}, 0
    for i, (key, port) in enumerate(ports.items()):
        builder.Connect(port, mux.get_input_port(i))
        columns[key] = slice(start, start + port.size())
        start += port.size()
    return Loggers(sink, columns)


def read_logs(loggers: Loggers | None, root_context: Context) -> dict[str, np.ndarray]:
    """Each logged signal's samples as an (N x size) array by name, and their times as ``t``
    (nothing if ``loggers`` is None)."""
    if loggers is None:
        return {}
    log = loggers.sink.FindLog(root_context)
    data = log.data()
    logs = {"t": log.sample_times().copy()}
    for key, columns in loggers.columns.items():
        logs[key] = data[columns].T.copy()
    return logs


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Writes ``arrays`` like numpy.savez (``numpy.load`` reads it), but byte-for-byte
    reproducible: fixed zip timestamps and sorted names. Creates the folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, array in sorted(arrays.items()):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asanyarray(array), allow_pickle=False)
            z.writestr(zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0)),
                       buf.getvalue())
