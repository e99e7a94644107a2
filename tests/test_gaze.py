"""Ray casting, the gaze sample, the ray caster system, recorded-gaze replay."""

import numpy as np
import pytest
import trimesh
from pydrake.math import RollPitchYaw

from ortho_drake.builders.preflight_checks import preflight
from ortho_drake.config.scenario import Scenario, ScenarioError, load_scenario
from ortho_drake.gaze.gaze_behavior import GazeBehavior
from ortho_drake.gaze.sample import direction_from_quaternion, make_sample, sample_ray
from ortho_drake.gaze.scene import LABELS, NONE, GazeScene, LabelledRayCaster, label_id
from ortho_drake.patient.geometry import task_geometry
from ortho_drake.systems.controller.gaze_ray_caster import GazeRayCaster
from ortho_drake.systems.station.gaze_replay import (
    GazeCsvError,
    GazeReplaySource,
    load_gaze_csv,
    write_gaze_csv,
)


def test_ray_hits_a_plane_a_sphere_and_misses_analytically():
    plane = trimesh.creation.box(extents=[2.0, 2.0, 0.02])
    plane.apply_translation([0, 0, -0.01])  # top face at z = 0
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=0.5)
    sphere.apply_translation([3.0, 0.0, 0.0])
    caster = LabelledRayCaster([(0, plane), (1, sphere)])
    o = np.array([0.2, -0.3, 1.0])
    d = np.array([0.1, 0.2, -1.0]) / np.linalg.norm([0.1, 0.2, -1.0])
    t, label = caster.first_hit(o, d)
    assert label == 0
    np.testing.assert_allclose(o + t * d, o + (1.0 / -d[2]) * d, atol=1e-12)  # exact on z = 0
    t, label = caster.first_hit(np.array([1.5, 0.1, 0.0]), np.array([1.0, 0.0, 0.0]))
    assert label == 1
    # First intersection with the sphere |p - c| = 0.5 (a fine mesh: within its chord error).
    oc = np.array([1.5, 0.1, 0.0]) - [3.0, 0.0, 0.0]
    t_exact = -oc[0] - np.sqrt(oc[0] ** 2 - (oc @ oc - 0.25))
    assert t == pytest.approx(t_exact, abs=1e-3)
    assert caster.first_hit(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]))[1] == NONE
    # From inside the sphere the ray meets its inner surface: the sphere's label.
    t, label = caster.first_hit(np.array([3.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    assert label == 1 and t == pytest.approx(0.5, abs=1e-3)


def _scene(s: Scenario) -> GazeScene:
    return GazeScene(s.scene, task_geometry(s))


def test_default_scene_labels_and_size():
    s = Scenario()
    scene = _scene(s)
    assert scene.triangle_count >= 20000
    eye = np.array(s.scene.p_R_eye)
    cases = {"display": np.array(s.scene.p_RD), "wall": np.array([0.0, 2.5, 1.6]),
             "drill": scene.X_RTh @ np.array([0, 0, -0.1]),
             "vertebra": scene.X_RTh @ np.array([0, 0, 0.05])}
    for label, target in cases.items():
        point, hit = scene.cast(eye, target - eye)
        assert LABELS[hit] == label, label
        assert np.linalg.norm(np.cross(point - eye, target - eye)) < 1e-9  # on the ray
    assert scene.cast(eye, [0.0, 0.0, 1.0]) == (None, NONE)  # up: no ceiling in the mesh
    # The AR drill moves with the handle.
    target = scene.X_RTh @ np.array([0.0, 0.0, -0.1])
    moved = scene.cast(eye, target - eye, x_Th=np.array([0.05, 0.0, 0.0]))[1]
    assert moved != label_id("drill")


def test_many_rays_in_one_call_hit_what_each_ray_cast_alone_hits():
    s = Scenario()
    scene = _scene(s)
    eye = np.array(s.scene.p_R_eye)
    rng = np.random.default_rng(4)
    # Toward the AR scene, the room, the sky (misses): every label and NONE among them.
    targets = np.vstack([scene.X_RTh @ np.array([0.0, 0.0, -0.1]),
                         scene.X_RTh @ np.array([0.0, 0.0, 0.05]),
                         rng.uniform([-2, -1, -0.5], [2, 3, 3], (300, 3))])
    x_Th = np.array([0.004, -0.002, 0.01])
    labels = scene.labels_hit(eye, targets - eye, x_Th)
    alone = [scene.cast(eye, target - eye, x_Th)[1] for target in targets]
    np.testing.assert_array_equal(labels, alone)
    assert {label_id("drill"), label_id("vertebra"), NONE} <= set(labels.tolist())
    caster = scene._static
    d = (targets - eye) / np.linalg.norm(targets - eye, axis=1)[:, None]
    t, hit = caster.first_hits(np.broadcast_to(eye, d.shape), d)
    for k in range(0, len(d), 7):
        t_k, label_k = caster.first_hit(eye, d[k])
        assert hit[k] == label_k and (t[k] == t_k or abs(t[k] - t_k) < 1e-12)


def test_a_fixation_target_is_drawn_as_if_candidates_were_cast_one_by_one():
    """The participant's point on an object: the rule is "draw a candidate, cast it, draw
    again until one is seen (20 tries)"; the batched search gives the same point and leaves the
    random stream where that rule leaves it, for objects often hidden or missed."""
    s = Scenario()
    scene = _scene(s)
    behavior = GazeBehavior(s, scene, seed=11)
    reference = GazeBehavior(s, scene, seed=11)

    def one_by_one(b: GazeBehavior, label: str, t: float) -> np.ndarray:
        eye, want = b.eye(t), label_id(label)
        point = b._candidate(label)
        for _ in range(20):
            hit, hit_label = b.scene.cast(eye, point - eye, b.x_Th)
            if hit is not None and hit_label == want:
                return hit
            point = b._candidate(label)
        return point

    batches = []
    labels_hit = scene.labels_hit
    scene.labels_hit = lambda *args: batches.append(1) or labels_hit(*args)
    for k in range(120):
        label = ["display", "drill", "haptic_device", "path", "vertebra", "table"][k % 6]
        t = 0.37 * k
        np.testing.assert_array_equal(behavior._point_on(label, t),
                                      one_by_one(reference, label, t))
    assert behavior.rng.random() == reference.rng.random()
    assert len(batches) >= 10  # the first candidate was hidden that often: the batch was used


def test_sample_ray_uses_head_pose_and_rejects_bad_samples():
    R = RollPitchYaw(0.1, -0.2, 0.5).ToRotationMatrix()
    d_H = np.array([0.0, 0.6, 0.8])
    s = make_sample(1.0, True, [0.1, 0.2, 1.5], R, [0.0, 0.03, 0.0], d_H)
    o, d = sample_ray(s)
    np.testing.assert_allclose(o, np.array([0.1, 0.2, 1.5]) + R.matrix() @ [0, 0.03, 0])
    np.testing.assert_allclose(d, R.matrix() @ d_H)
    q = RollPitchYaw(0.3, 0.0, 0.0).ToQuaternion()
    np.testing.assert_allclose(direction_from_quaternion([q.w(), q.x(), q.y(), q.z()]),
                               RollPitchYaw(0.3, 0, 0).ToRotationMatrix().col(2))
    bad = s.copy()
    bad[5:9] = np.nan
    with pytest.raises(ValueError, match=r"t = 1\.0: head quaternion"):
        sample_ray(bad)
    bad = s.copy()
    bad[12:15] = 0.0
    with pytest.raises(ValueError, match=r"t = 1\.0: gaze direction .* no length"):
        sample_ray(bad)
    with pytest.raises(ValueError, match="not a rotation"):
        direction_from_quaternion([0, 0, 0, 0])


def test_ray_caster_casts_each_sample_once_where_the_drill_was_and_keeps_blinks_invalid():
    from pydrake.math import RotationMatrix
    from pydrake.systems.analysis import Simulator

    s = Scenario()
    scene = _scene(s)
    caster = GazeRayCaster(scene, s.segmenter.poll_rate)
    simulator = Simulator(caster)
    ctx = simulator.get_mutable_context()
    assert caster.GetOutputPort("gaze").Eval(ctx)[0] == -np.inf  # no sample yet
    caster.GetInputPort("x_Th").FixValue(ctx, np.zeros(3))
    eye = np.array(s.scene.p_R_eye)
    at_drill = scene.X_RTh @ np.array([0.0, 0.0, -0.1]) - eye  # the AR drill at home
    sample = make_sample(0.5, True, eye, RotationMatrix(), np.zeros(3), at_drill)
    caster.GetInputPort("sample").FixValue(ctx, sample)
    simulator.AdvanceTo(0.01)
    out = caster.GetOutputPort("gaze").Eval(ctx).copy()
    assert out[0] == 0.5 and out[1] == 1.0 and LABELS[int(out[2])] == "drill"
    # The handle moves the AR drill away: the sample already cast keeps its result ...
    caster.GetInputPort("x_Th").FixValue(ctx, np.array([0.05, 0.0, 0.0]))
    simulator.AdvanceTo(0.02)
    np.testing.assert_array_equal(caster.GetOutputPort("gaze").Eval(ctx), out)
    # ... and the next sample along the same ray is cast with the drill where it is now.
    sample[0] = 0.533
    caster.GetInputPort("sample").FixValue(ctx, sample)
    simulator.AdvanceTo(0.03)
    out = caster.GetOutputPort("gaze").Eval(ctx)
    assert out[0] == 0.533 and LABELS[int(out[2])] != "drill"
    sample[0], sample[1] = 0.6, 0.0  # a blink
    caster.GetInputPort("sample").FixValue(ctx, sample)
    simulator.AdvanceTo(0.04)
    out = caster.GetOutputPort("gaze").Eval(ctx)
    assert out[1] == 0.0 and out[2] == NONE and np.all(np.isnan(out[3:]))


def _csv(tmp_path, header, rows):
    path = tmp_path / "gaze.csv"
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(r) for r in rows) + "\n")
    return path


HEADER = ["timestamp", "valid", "head_px", "head_py", "head_pz", "head_qw", "head_qx",
          "head_qy", "head_qz", "origin_x", "origin_y", "origin_z", "dir_x", "dir_y", "dir_z"]
ROW = ["0.0", "1", "0", "-0.5", "1.45", "1", "0", "0", "0", "0", "0", "0", "0", "0.8", "-0.6"]


def test_gaze_csv_round_trip_and_quaternion_form(tmp_path):
    samples = np.array([[float(v) for v in ROW], [0.033, 0, *[0.0] * 13]])
    samples[1, 5] = 1.0
    path = tmp_path / "g.csv"
    write_gaze_csv(path, samples)
    back = load_gaze_csv(path)
    np.testing.assert_allclose(back[0], samples[0])
    assert back[1, 0] == 0.033 and back[1, 1] == 0.0
    q = RollPitchYaw(-2.2, 0.0, 0.0).ToQuaternion()
    header = HEADER[:12] + ["gaze_qw", "gaze_qx", "gaze_qy", "gaze_qz"]
    row = ROW[:12] + [repr(q.w()), repr(q.x()), repr(q.y()), repr(q.z())]
    got = load_gaze_csv(_csv(tmp_path, header, [row]))
    np.testing.assert_allclose(got[0, 12:15], RollPitchYaw(-2.2, 0, 0).ToRotationMatrix().col(2))


@pytest.mark.parametrize("header, rows, match", [
    (HEADER[:1] + HEADER[2:], [ROW[:1] + ROW[2:]], r"missing column\(s\) \['valid'\]"),
    (HEADER[:12], [ROW[:12]], "missing the gaze direction"),
    (HEADER, [ROW, ["0.1", "1", "x"] + ROW[3:]], r"row 2, column 'head_px': 'x' is not a number"),
    (HEADER, [ROW, ROW], r"row 2: timestamp 0\.0 does not increase \(row 1: 0\.0\)"),
    (HEADER, [["0.1"] + ROW[1:], ROW], r"row 2: timestamp 0\.0 does not increase"),
    (HEADER, [ROW[:12] + ["0", "0", "0"]], r"row 1: direction .* has no length"),
    (HEADER, [ROW[:5] + ["0", "0", "0", "0"] + ROW[9:]], r"row 1: head quaternion"),
    (HEADER, [ROW[:5] + ["nan", "0", "0", "0"] + ROW[9:]],
     r"row 1, column 'head_qw': 'nan' is not a finite number"),
    (HEADER, [["nan"] + ROW[1:], ["0.1"] + ROW[1:]],
     r"row 1, column 'timestamp': 'nan' is not a finite number"),
    (HEADER, [ROW[:1] + ["nan"] + ROW[2:]], r"row 1, column 'valid': 'nan' is not a finite"),
    (HEADER, [ROW[:1] + ["0.5"] + ROW[2:]], r"row 1, column 'valid': '0\.5' must be 0 or 1"),
    (HEADER, [ROW, ["0.1", "1", "nan"] + ROW[3:]],
     r"row 2, column 'head_px': 'nan' is not a finite number"),
    (HEADER, [ROW[:9] + ["inf"] + ROW[10:]], r"row 1, column 'origin_x': 'inf' is not a finite"),
    (HEADER, [ROW[:12] + ["nan", "0", "1"]], r"row 1, column 'dir_x': 'nan' is not a finite"),
    (HEADER, [], "no samples"),
])
def test_malformed_gaze_csv_names_file_row_and_column(tmp_path, header, rows, match):
    path = _csv(tmp_path, header, rows)
    with pytest.raises(GazeCsvError, match=f"^{path}: {match}"):
        load_gaze_csv(path)


def test_missing_gaze_csv_and_a_folder_are_named(tmp_path):
    with pytest.raises(GazeCsvError, match=r"gaze recording '.*nope\.csv': no such file"):
        load_gaze_csv(tmp_path / "nope.csv")
    with pytest.raises(GazeCsvError, match=r"is not a file \(a directory\?\)"):
        load_gaze_csv(tmp_path)


def test_the_shipped_example_recording_loads_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    samples = load_gaze_csv("example_gaze.csv")
    assert len(samples) >= 100 and np.all(np.diff(samples[:, 0]) > 0)


def test_replay_source_holds_the_last_sample():
    samples = np.zeros((3, 15))
    samples[:, 0] = [0.0, 0.1, 0.25]
    samples[:, 5] = 1.0
    src = GazeReplaySource(samples)
    ctx = src.CreateDefaultContext()
    for t, expected in ((0.05, 0.0), (0.1, 0.1), (0.2, 0.1), (9.0, 0.25)):
        ctx.SetTime(t)
        assert src.get_output_port().Eval(ctx)[0] == expected
    ctx.SetTime(-0.5)
    assert src.get_output_port().Eval(ctx)[0] == -1.0  # before the recording: placeholder
    with pytest.raises(ValueError, match="N x 15"):
        GazeReplaySource(np.zeros((3, 14)))
    s = load_scenario(scenario_text="{gaze_replay: example_gaze.csv}")
    assert s.gaze_replay == "example_gaze.csv"
    s = load_scenario(scenario_text="{gaze_replay: rec.csv}")  # a field: it could be made later
    with pytest.raises(ScenarioError, match=r"gaze_replay = 'rec\.csv': .* no such file"):
        preflight(s)  # checked against the world before a run


def test_the_shipped_example_recording_is_the_generators_output(tmp_path):
    from ortho_drake.builders.example_gaze import write_example
    from ortho_drake.config.resources import EXAMPLE_GAZE

    # The shipped file was written on another processor: its numbers agree to 1e-9 relative
    # (libm's and numba's kernels differ in the last bits between CPUs), its header, sample
    # count and validity flags exactly (README "Reproducibility").
    written = write_example(tmp_path / "g.csv")
    assert written.read_text().splitlines()[0] == EXAMPLE_GAZE.read_text().splitlines()[0]
    ours, shipped = (np.loadtxt(f, delimiter=",", skiprows=1) for f in (written, EXAMPLE_GAZE))
    assert ours.shape == shipped.shape
    np.testing.assert_array_equal(ours[:, 1], shipped[:, 1])
    np.testing.assert_allclose(ours, shipped, rtol=1e-9, atol=1e-12)
