"""Logging output ports with Drake's VectorLogSink and reading the logs back as arrays."""

from __future__ import annotations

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
