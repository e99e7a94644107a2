"""The AR overlay on the HoloLens 2 through hl2ss's Remote Unity Scene
(ortho_drake/hardware/hl2ss_rus.py), against the stand-in's RemoteUnityScene rules
(ortho_drake/hardware/hl2ss_emulator.py): what Unity is told to draw, taken back into the room
with Unity's own conventions, is where the scene (ortho_drake/gaze/scene.py) has it."""

import time

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource
from scipy.spatial.transform import Rotation

from ortho_drake.config.scenario import Hl2ssGazeDriver, ScenarioError, load_scenario
from ortho_drake.gaze.scene import GazeScene
from ortho_drake.hardware import hl2ss_rus as rus
from ortho_drake.hardware.hl2ss_emulator import Hl2ssHeadsetEmulator
from ortho_drake.hardware.hl2ss_rus import ArOverlay, RusLink, overlay_period, overlay_scene
from ortho_drake.patient.geometry import task_geometry

# A headset world turned and moved in the room (not the default), so a wrong frame shows.
RPY_RA, P_RA = [np.pi / 2, 0.0, 0.6], [0.3, -0.2, 0.1]
X_RA = RigidTransform(RollPitchYaw(RPY_RA), P_RA)
# The device tilted on the table, so the drill's axis is not vertical: a rotation that is
# wrong about the vertical alone (the mirror's) shows too.
SCENARIO = load_scenario(scenario_text="{scene: {rpy_RH: [2.8, 0.25, 0.3]}}")
GEOMETRY = task_geometry(SCENARIO)


def _config(headset) -> Hl2ssGazeDriver:
    return Hl2ssGazeDriver(host="127.0.0.1", rus_port=headset.rus_port, p_RA=P_RA,
                           rpy_RA=RPY_RA, ar_overlay=True)


def _room(o: dict) -> tuple[np.ndarray, np.ndarray]:
    """A Unity object's centre and its rotation matrix (columns: its local axes), in the room:
    Unity's quaternion (x, y, z, w) read as Unity does, its world (x, y, z) being A's
    (x, y, -z)."""
    S = np.diag([1.0, 1.0, -1.0])
    R_unity = Rotation.from_quat(o["rotation"]).as_matrix()  # scalar-last, as Unity's
    R = X_RA.rotation().matrix()
    return X_RA @ (S @ o["position"]), R @ S @ R_unity


def _cylinder_ends(o: dict) -> tuple[np.ndarray, np.ndarray]:
    """Unity's cylinder primitive: 2 long along its local y, scaled."""
    centre, axes = _room(o)
    half = axes[:, 1] * o["scale"][1]
    return centre - half, centre + half


def _wait(condition, seconds=3.0):
    end = time.monotonic() + seconds
    while not condition() and time.monotonic() < end:
        time.sleep(0.01)
    return condition()


def _drawn(headset, link, x_Th, depth):
    frames = link.frames
    link.show(x_Th, depth)
    assert _wait(lambda: link.frames > frames)
    return {o["kind"] if o["kind"] == "text" else key: o for key, o in headset.objects.items()}


def test_the_overlay_is_where_the_scene_has_it_in_the_room():
    scene = GazeScene(SCENARIO.scene, GEOMETRY)
    x_Th = np.array([0.004, -0.003, 0.021])
    with Hl2ssHeadsetEmulator(lambda t: None, X_RA) as headset:
        link = RusLink(_config(headset), overlay_scene(_config(headset), GEOMETRY))
        try:
            drawn = _drawn(headset, link, x_Th, 0.0123)
        finally:
            link.close()
        assert headset.objects == {}  # removed at the end
    cylinders = [o for o in drawn.values() if o["kind"] == rus.CYLINDER]
    spheres = [o for o in drawn.values() if o["kind"] == rus.SPHERE]
    assert len(cylinders) == 3 and len(spheres) == 1 and "text" in drawn
    assert all(o["active"] for o in drawn.values())
    X_Th = GEOMETRY.X_RTh
    bottom = X_Th @ [0.0, 0.0, GEOMETRY.z_stop]
    # The path from the entry to the plan's bottom, the target on the bottom (float32 on the
    # wire: 1e-6 m).
    entry = X_Th @ np.zeros(3)

    def joins(o, a, b) -> bool:
        p, q = _cylinder_ends(o)
        return bool(min(np.abs(p - a).max() + np.abs(q - b).max(),
                        np.abs(p - b).max() + np.abs(q - a).max()) < 2e-5)

    path = [o for o in cylinders if joins(o, entry, bottom)]
    assert len(path) == 1
    assert path[0]["scale"][0] / 2 == pytest.approx(0.003 * GEOMETRY.k_scale, abs=1e-6)
    np.testing.assert_allclose(_room(spheres[0])[0], bottom, atol=1e-5)
    # The drill: its mesh in the scene, at the handle, spans exactly the two drawn cylinders.
    mesh = scene.drill.mesh.copy()
    mesh.apply_transform(scene.X_R_drill(x_Th).GetAsMatrix4())
    drill = [o for o in cylinders if o is not path[0]]
    ends = np.array([p for o in drill for p in _cylinder_ends(o)])
    axis = scene.X_R_drill(x_Th).rotation().matrix()[:, 2]  # +z of T_h: into the bone
    along = mesh.vertices @ axis
    tip = mesh.vertices[np.argmax(along)]
    np.testing.assert_allclose(ends[np.argmax(ends @ axis)] @ axis, tip @ axis, atol=1e-5)
    np.testing.assert_allclose(ends[np.argmin(ends @ axis)] @ axis, along.min(), atol=1e-5)
    np.testing.assert_allclose(ends[np.argmax(ends @ axis)],
                               scene.X_R_drill(x_Th).translation(), atol=1e-5)
    radii = sorted(o["scale"][0] / 2 for o in drill)
    off_axis = np.linalg.norm(np.cross(mesh.vertices - scene.X_R_drill(x_Th).translation(), axis),
                              axis=1)
    assert radii[-1] == pytest.approx(off_axis.max(), abs=1e-5)
    # The read-out says the depth and faces the seated surgeon, who looks along +y of the room
    # (TextMeshPro is read looking along its local +z, its x to the right, y up).
    text = drawn["text"]
    assert text["text"] == "depth 12.3 / 30 mm"
    _, axes = _room(text)
    np.testing.assert_allclose(axes, np.eye(3)[:, [0, 2, 1]], atol=1e-5)


def test_the_overlay_is_drawn_again_when_unity_loses_its_objects():
    with Hl2ssHeadsetEmulator(lambda t: None, X_RA) as headset:
        link = RusLink(_config(headset), overlay_scene(_config(headset), GEOMETRY))
        try:
            _drawn(headset, link, np.zeros(3), 0.0)
            headset.objects.clear()  # the Unity scene reloaded
            link.show(np.zeros(3), 0.001)
            assert _wait(lambda: link.connections == 2 and len(headset.objects) == 5)
            assert _drawn(headset, link, np.zeros(3), 0.002)["text"]["text"].startswith(
                "depth 2.0")
        finally:
            link.close()
        assert headset.objects == {}


def test_a_redraw_after_unity_lost_one_object_leaves_no_stale_copy():
    """Unity lost the read-out only: the new session removes the four survivors before it
    draws the five objects again."""
    with Hl2ssHeadsetEmulator(lambda t: None, X_RA) as headset:
        link = RusLink(_config(headset), overlay_scene(_config(headset), GEOMETRY))
        try:
            first = _drawn(headset, link, np.zeros(3), 0.0)
            del headset.objects[next(k for k, o in headset.objects.items() if o["kind"] == "text")]
            link.show(np.zeros(3), 0.001)
            assert _wait(lambda: link.connections == 2 and len(headset.objects) == 5)
            again = _drawn(headset, link, np.zeros(3), 0.002)
            assert len(headset.objects) == 5 and not set(first) & set(headset.objects)
            assert again["text"]["text"].startswith("depth 2.0")
        finally:
            link.close()
        assert headset.objects == {}


def test_the_overlay_updates_in_display_lists_at_most_30_times_a_second():
    """An ``ArOverlay`` in a Diagram paced at real time: one display list per publish, each
    the drill's two moves and the read-out, and no more lists than the period allows."""
    with Hl2ssHeadsetEmulator(lambda t: None, X_RA) as headset:
        config = _config(headset)
        link = RusLink(config, overlay_scene(config, GEOMETRY))
        builder = DiagramBuilder()
        overlay = builder.AddSystem(ArOverlay(config, link))
        for name, value in (("x_Th", [0.0, 0.0, 0.01]), ("depth", [0.002])):
            builder.Connect(builder.AddSystem(ConstantVectorSource(value)).get_output_port(),
                            overlay.GetInputPort(name))
        simulator = Simulator(builder.Build())
        simulator.set_target_realtime_rate(1.0)
        assert _wait(lambda: len(headset.objects) == 5 and all(
            o["active"] for o in headset.objects.values()))
        simulator.AdvanceTo(1.0)
        link.close()
    assert overlay_period(30.0) == pytest.approx(0.034)  # on the 1 ms grid, <= 30 Hz
    updates = headset.display_lists[2:]  # after the creation and the set-up
    assert 20 <= len(updates) <= 1.0 / 0.034 + 1
    for _, commands in updates[:-1]:
        assert [kind for kind, _, _ in commands] == [rus.SET_WORLD_TRANSFORM] * 2 + [rus.SET_TEXT]
        assert all(result == 1 for _, _, result in commands)
    assert [kind for kind, _, _ in headset.display_lists[-1][1]] == [rus.REMOVE] * 5


@pytest.mark.parametrize(("rate", "says"), [(0.0, "must be > 0.0"), (31.0, "must be <= 30.0"),
                                           (60.0, "must be <= 30.0")])
def test_an_overlay_rate_out_of_0_to_30_hz_is_refused(rate, says):
    with pytest.raises(ScenarioError, match=rf"hardware.gaze.overlay_rate = {rate}: {says}"):
        load_scenario(scenario_text="{hardware: {gaze: !Hl2ssGazeDriver {host: 127.0.0.1, "
                                    f"ar_overlay: true, overlay_rate: {rate}}}}}}}")


def test_unity_pose_mirrors_z_and_the_rotation():
    X = RigidTransform(RollPitchYaw(0.3, -0.7, 1.1), [0.1, 0.2, 0.3])
    position, q = rus.unity_pose(X)
    np.testing.assert_allclose(position, [0.1, 0.2, -0.3])
    S = np.diag([1.0, 1.0, -1.0])
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(),
                               S @ X.rotation().matrix() @ S, atol=1e-12)
