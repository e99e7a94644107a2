"""The AR vertebra for the headset's Unity app: a mesh file, since hl2ss's Remote Unity Scene
has no command to send one (``hardware/hl2ss_rus.py`` draws the rest).

``export_ar_scene(scenario, out)`` writes the vertebra of the trial's AR scene
(``gaze/scene.py``: the CT's bone surface, or the stylised vertebra, k_scale times real size,
registered to the handle's frame T_h) placed in the headset's world through the scenario's
registration (``hardware.gaze``'s ``p_RA``, ``rpy_RA``), as ``vertebra.glb`` (glTF 2.0,
binary) and ``vertebra.obj``, and ``ar_scene.json`` with the entry point and the plan's bottom
in Unity's world, to check the import against the overlay's path and target.

Coordinates. Unity's world is the hl2ss world A mirrored in z (a point (x, y, z) of A is
(x, y, -z) in Unity: ``hl2ss_rus.unity_pose``). glTF is right-handed, and Unity's glTF
importers mirror x on import (UnityGLTF: ``SchemaExtensions.CoordinateSpaceConversionScale``
= (-1, 1, 1)), so the file holds each point of A turned half a turn about +y, (-x, y, -z):
imported and left at the Unity origin, unscaled, the vertebra is where the overlay draws the
path. The OBJ holds the same coordinates (for an importer that mirrors x the same way).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ortho_drake.config.scenario import Hl2ssGazeDriver, Scenario, ScenarioError
from ortho_drake.gaze.scene import GazeScene
from ortho_drake.hardware.hl2ss_eet import room_from_headset_world
from ortho_drake.hardware.hl2ss_rus import MIRROR
from ortho_drake.patient.geometry import task_geometry

HALF_TURN_Y = np.diag([-1.0, 1.0, -1.0])  # A to the file: what a mirror in x makes Unity's


def export_ar_scene(scenario: Scenario, out: Path) -> list[Path]:
    """Writes ``vertebra.glb``, ``vertebra.obj`` and ``ar_scene.json`` into ``out``; returns
    their paths. The scenario's ``hardware.gaze`` must be the HoloLens 2's (its registration)."""
    gaze = scenario.hardware.gaze
    if not isinstance(gaze, Hl2ssGazeDriver):
        raise ScenarioError(f"hardware.gaze is !{type(gaze).__name__}: the AR scene is placed "
                            "in the HoloLens 2's world by hardware.gaze: !Hl2ssGazeDriver's "
                            "p_RA and rpy_RA (ortho-drake register-headset measures them)")
    geometry = task_geometry(scenario)
    scene = GazeScene(scenario.scene, geometry)
    vertebra = next(o for o in scene.objects if o.label == "vertebra")
    X_AR = room_from_headset_world(gaze).inverse()
    X_AO = X_AR @ vertebra.X_RO
    mesh = vertebra.mesh.copy()
    X_file = np.eye(4)
    X_file[:3, :3] = HALF_TURN_Y @ X_AO.rotation().matrix()
    X_file[:3, 3] = HALF_TURN_Y @ X_AO.translation()
    mesh.apply_transform(X_file)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "vertebra.glb", out / "vertebra.obj", out / "ar_scene.json"]
    mesh.export(paths[0])
    mesh.export(paths[1])
    X_ATh = X_AR @ geometry.X_RTh
    paths[2].write_text(json.dumps({
        "units": "m",
        "k_scale": geometry.k_scale,
        "triangles": int(len(mesh.faces)),
        "file_coordinates": "hl2ss world (x, y, z) written as (-x, y, -z)",
        "entry_unity": (MIRROR @ (X_ATh @ np.zeros(3))).round(6).tolist(),
        "target_unity": (MIRROR @ (X_ATh @ [0.0, 0.0, geometry.z_stop])).round(6).tolist(),
        "p_RA": list(gaze.p_RA), "rpy_RA": list(gaze.rpy_RA),
    }, indent=2))
    return paths
