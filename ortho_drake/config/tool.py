"""The tool on the F/T sensor as the controller knows it: offset, mass, centre of mass, mounting.

``tool_parameters(scenario.tool)`` gives what the controller's gravity compensation uses
(``systems/controller/ft_to_task_force.py``): the scenario's ``tool`` fields, or, when
``tool.calibration`` names a file, the offset, mass and centre of mass that
``ortho-drake ft-calibrate`` identified and wrote there (``ft_calibration.py``).

A calibration file is YAML with ``mass`` (kg), ``com_S`` (3, m), ``offset_S`` (6, N and N*m)
and, for the record, ``residual_N`` and ``poses``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from pydrake.math import RollPitchYaw

from ortho_drake.config.scenario import ScenarioError, ToolConfig


@dataclass
class ToolParameters:
    """What the gravity compensation uses."""

    mass: float  # kg
    com_S: np.ndarray  # (3,) m, in the sensor frame S
    offset_S: np.ndarray  # (6,) N, N*m: the unloaded sensor's reading
    R_FS: np.ndarray  # (3, 3): the sensor frame in the flange frame


CALIBRATION_FIELDS = {"mass": 1, "com_S": 3, "offset_S": 6}


def read_calibration(path: str | Path) -> dict:
    """The ``mass``, ``com_S`` and ``offset_S`` of a calibration file; ScenarioError naming the
    file and what is wrong with it."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as error:
        raise ScenarioError(f"tool.calibration = {str(path)!r}: cannot be read "
                            f"({error.strerror}); write it with `ortho-drake ft-calibrate`"
                            ) from None
    except (yaml.YAMLError, UnicodeDecodeError) as error:
        raise ScenarioError(f"tool.calibration = {str(path)!r}: not a YAML calibration file "
                            f"({type(error).__name__})") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"tool.calibration = {str(path)!r}: not a calibration file "
                            "(expected a mapping with mass, com_S, offset_S)")
    values = {}
    for name, n in CALIBRATION_FIELDS.items():
        if name not in data:
            raise ScenarioError(f"tool.calibration = {str(path)!r}: has no {name}")
        try:
            value = np.atleast_1d(np.asarray(data[name], dtype=float))
        except (TypeError, ValueError):
            raise ScenarioError(f"tool.calibration {str(path)!r}: {name} = {data[name]!r} "
                                "is not numbers") from None
        if value.shape != (n,) or not np.all(np.isfinite(value)):
            raise ScenarioError(f"tool.calibration {str(path)!r}: {name} = {data[name]!r}: "
                                f"must be {n} finite number(s)")
        values[name] = value
    if not 0.0 <= values["mass"][0] <= 20.0:
        raise ScenarioError(f"tool.calibration {str(path)!r}: mass = {values['mass'][0]!r}: "
                            "must be in [0, 20] kg")
    return {"mass": float(values["mass"][0]), "com_S": values["com_S"],
            "offset_S": values["offset_S"]}


def tool_parameters(tool: ToolConfig) -> ToolParameters:
    """The tool as ``tool`` gives it, its calibration file's values replacing its own."""
    R_FS = RollPitchYaw(np.asarray(tool.rpy_FS, float)).ToRotationMatrix().matrix()
    if tool.calibration:
        calibration = read_calibration(tool.calibration)
        return ToolParameters(calibration["mass"], calibration["com_S"],
                              calibration["offset_S"], R_FS)
    return ToolParameters(float(tool.mass), np.array(tool.com_S, float),
                          np.array(tool.offset_S, float), R_FS)
