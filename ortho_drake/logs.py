"""Logging output ports with Drake's VectorLogSink, reading the logs back as arrays, and
writing them to a .npz file (the one writer every command uses)."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
from pydrake.systems.framework import Context, DiagramBuilder
from pydrake.systems.primitives import VectorLogSink


def add_loggers(builder: DiagramBuilder, ports: dict, period: float) -> dict:
    """A VectorLogSink (named ``log_<name>``) on each output port; returns them by name."""
    sinks = {}
    for name, port in ports.items():
        sink = builder.AddNamedSystem(f"log_{name}", VectorLogSink(port.size(), period))
        builder.Connect(port, sink.get_input_port())
        sinks[name] = sink
    return sinks


def read_logs(sinks: dict, root_context: Context) -> dict[str, np.ndarray]:
    """Each sink's samples as an (N x size) array by name, and their common times as ``t``."""
    logs: dict[str, np.ndarray] = {}
    for name, sink in sinks.items():
        log = sink.FindLog(root_context)
        logs["t"] = log.sample_times().copy()
        logs[name] = log.data().T.copy()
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
