"""A timer harness: wall time spent in each Python LeafSystem callback of a trial, per
simulated millisecond. Off in normal runs: ``install()`` wraps the callbacks of the project's
system classes before any is built, so only a benchmark that asks for it pays for it.
"""

from __future__ import annotations

import collections
import functools
import importlib
import inspect
import time

# The modules whose systems have Python callbacks (the affine map, impedance law, weight and
# speedj ramp are Drake C++ systems).
MODULES = ("station.haptic_plant", "station.drill_bone", "station.ft_sensor",
           "controller.ft_to_task_force",
           "controller.ur5_servo", "participant.surgeon_hand", "participant.surgeon_gaze",
           "station.eye_tracker", "controller.gaze_ray_caster", "controller.attention",
           "participant.distraction", "controller.safety", "controller.measured_depth")
PREFIXES = ("_step", "_update", "_calc", "_poll")

totals: dict[str, float] = collections.defaultdict(float)
own: dict[str, float] = collections.defaultdict(float)  # less the nested callbacks' time
calls: collections.Counter = collections.Counter()
_nested: list[float] = []  # per open callback, the time of the callbacks inside it


def install() -> None:
    """Wraps every event and output callback (``_step``, ``_update``, ``_calc*``, ``_poll``)
    of the project's LeafSystems with a timer. A callback's total includes the callbacks nested
    in it (an output evaluated inside an update); its own time does not."""
    for name in MODULES:
        module = importlib.import_module(f"ortho_drake.systems.{name}")
        for cls_name, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ != module.__name__:
                continue
            for attr, function in list(vars(cls).items()):
                if attr.startswith(PREFIXES) and callable(function):
                    setattr(cls, attr, _timed(function, f"{cls_name}.{attr}"))


def _timed(function, key: str):
    @functools.wraps(function)
    def timed(*args, **kwargs):
        _nested.append(0.0)
        t0 = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            elapsed = time.perf_counter() - t0
            totals[key] += elapsed
            own[key] += elapsed - _nested.pop()
            if _nested:
                _nested[-1] += elapsed
            calls[key] += 1
    return timed


def table(simulated: float) -> list[dict]:
    """Per callback: microseconds per simulated millisecond, in all and its own (without the
    callbacks nested in it), and calls per simulated second; the own times sort the table."""
    return [{"callback": key, "us_per_sim_ms": totals[key] / simulated * 1e3,
             "own_us_per_sim_ms": own[key] / simulated * 1e3,
             "calls_per_s": calls[key] / simulated}
            for key in sorted(totals, key=lambda k: -own[k])]
