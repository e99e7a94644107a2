"""The AR vertebra exported for the headset's Unity app (ortho_drake/visual/ar_scene_export.py):
imported as a Unity glTF importer does (mirror x), it is where the scene has it in the room
and where the overlay draws the path."""

import json

import numpy as np
import trimesh
from pydrake.math import RigidTransform, RollPitchYaw

from ortho_drake.cli import main
from ortho_drake.config.scenario import load_scenario
from ortho_drake.gaze.scene import GazeScene
from ortho_drake.hardware.hl2ss_rus import overlay_scene
from ortho_drake.patient.geometry import task_geometry

RPY_RA, P_RA = [np.pi / 2, 0.0, 0.6], [0.3, -0.2, 0.1]
TEXT = ("{scene: {rpy_RH: [2.8, 0.25, 0.3]}, hardware: {gaze: !Hl2ssGazeDriver {host: "
        f"127.0.0.1, p_RA: {P_RA}, rpy_RA: {RPY_RA}}}}}}}")


def _room(vertices_file: np.ndarray) -> np.ndarray:
    """File points into the room: Unity's glTF import (x mirrored), Unity to A (z mirrored),
    A to R."""
    unity = vertices_file * [-1.0, 1.0, 1.0]
    X_RA = RigidTransform(RollPitchYaw(RPY_RA), P_RA)
    return (X_RA @ (unity * [1.0, 1.0, -1.0]).T).T


def test_the_exported_vertebra_lands_where_the_scene_has_it(tmp_path, capsys):
    assert main(["export-ar-scene", "--scenario_text", TEXT, "--out", str(tmp_path)]) == 0
    assert "vertebra.glb" in capsys.readouterr().out
    scenario = load_scenario(scenario_text=TEXT)
    geometry = task_geometry(scenario)
    vertebra = next(o for o in GazeScene(scenario.scene, geometry).objects
                    if o.label == "vertebra")
    expected = (vertebra.X_RO @ vertebra.mesh.vertices.T).T
    for name in ("vertebra.glb", "vertebra.obj"):
        mesh = trimesh.load(tmp_path / name, force="mesh", process=False)
        assert len(mesh.vertices) == len(expected), name
        np.testing.assert_allclose(_room(np.asarray(mesh.vertices)), expected, atol=1e-5,
                                   err_msg=name)
    # The overlay's path starts at the JSON's entry and ends at its target (Unity's world).
    info = json.loads((tmp_path / "ar_scene.json").read_text())
    overlay = overlay_scene(scenario.hardware.gaze, geometry)
    _, _, centre, _, _ = overlay.static[0]  # the path's cylinder: centred between the two
    np.testing.assert_allclose(centre, (np.add(info["entry_unity"], info["target_unity"])) / 2,
                               atol=1e-5)
    np.testing.assert_allclose(overlay.static[1][2], info["target_unity"], atol=1e-5)


def test_exporting_without_the_headset_is_refused(tmp_path, capsys):
    assert main(["export-ar-scene", "--out", str(tmp_path)]) == 2
    assert "hardware.gaze is !SimGaze: the AR scene is placed in the HoloLens 2's world" in (
        capsys.readouterr().err)
