"""The patient from a CT in a scenario (ortho_drake/patient/patient.py): the bone along the plan,
the registration, the scene's vertebra, and a trial drilling the phantom."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from ortho_drake.builders.faults import entry_cortex, world_scenario
from ortho_drake.builders.preflight_checks import preflight
from ortho_drake.builders.trial import run_trial
from ortho_drake.config.scenario import ScenarioError, load_scenario
from ortho_drake.gaze.scene import vertebra_mesh
from ortho_drake.patient import phantom
from ortho_drake.patient.ct import write_nifti
from ortho_drake.patient.geometry import task_geometry, vertebra_pose
from ortho_drake.patient.patient import bone_layers, surface_V


def _phantom(text="{}"):
    """The scenario, checked against its CT as the command line does (the phantom is the
    default patient)."""
    return preflight(load_scenario(scenario_text=text))


def test_the_bone_along_the_plan_follows_the_ct():
    s = _phantom()
    layers = bone_layers(s.patient, s.protocol.target_depth)
    names = [layer.name for layer in layers]
    rho = np.array([layer.density for layer in layers])
    depth = (np.arange(len(layers)) + 0.5) * 0.25  # mm, each layer's middle
    # Cortex at the entry, cancellous through pedicle and body, the body's anterior cortex
    # last (the plan's line leaves the bone there: nothing after it).
    assert "cortical" in names[:6] and names[-3:].count("cortical") >= 1
    inner = (depth > 3.0) & (depth < depth[-1] - 3.0)
    assert set(np.array(names)[inner]) == {"cancellous"}
    np.testing.assert_allclose(rho[inner], phantom.HU_CANCELLOUS * 1e-3, atol=0.02)
    assert rho[:6].max() > 0.36 and rho[-6:].max() > 0.36
    assert sum(x.thickness for x in layers) == pytest.approx(depth[-1] * 1e-3 + 0.125e-3)
    # Without a CT: the layers of the scenario.
    layered = load_scenario("diagrams/scenarios.yaml", "synthetic_bone")
    assert bone_layers(layered.patient, 0.03) == layered.patient.layers


def test_a_users_nifti_goes_in_through_the_scenario_like_the_phantom(tmp_path):
    path = write_nifti(phantom.lumbar_phantom(), tmp_path / "l3.nii.gz")
    s = _phantom(f"{{patient: {{ct: '{path}'}}}}")
    mine, built_in = bone_layers(s.patient, 0.03), bone_layers(_phantom().patient, 0.03)
    assert len(mine) == len(built_in)  # the file holds the phantom's HU, rounded to integers
    np.testing.assert_allclose([x.density for x in mine], [x.density for x in built_in],
                               atol=2e-3)


def test_a_scenario_files_ct_is_the_one_beside_it(tmp_path, monkeypatch):
    """A relative patient.ct in a scenario file names the file in the scenario's folder, from
    whatever folder the command runs in."""
    folder = tmp_path / "case"
    folder.mkdir()
    write_nifti(phantom.lumbar_phantom(), folder / "l3.nii.gz")
    (folder / "scenarios.yaml").write_text("mine: {patient: {ct: l3.nii.gz}}\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    s = preflight(load_scenario(folder / "scenarios.yaml", "mine"))
    assert s.patient.ct == str(folder / "l3.nii.gz")
    assert len(bone_layers(s.patient, 0.03)) == len(bone_layers(_phantom().patient, 0.03))


def test_a_plan_copied_from_a_dicom_viewer_in_lps_is_the_same_plan():
    ras = _phantom()
    p = ras.patient
    lps = _phantom(f"{{patient: {{frame: LPS, p_VE: {[-p.p_VE[0], -p.p_VE[1], p.p_VE[2]]}, "
                   f"d_V: {[-p.d_V[0], -p.d_V[1], p.d_V[2]]}}}}}")
    assert np.allclose(task_geometry(lps).X_WT.GetAsMatrix4(),
                       task_geometry(ras).X_WT.GetAsMatrix4(), atol=1e-12)
    assert bone_layers(lps.patient, 0.03) == bone_layers(p, 0.03)
    with pytest.raises(ScenarioError, match=r"patient.frame = 'XYZ': must be RAS .* or LPS"):
        load_scenario(scenario_text="{patient: {frame: XYZ}}")


def test_a_plan_in_millimetres_is_refused_saying_so():
    with pytest.raises(ScenarioError, match=r"patient.p_VE = \[-18.9, -41.7, 0.0\] m: a "
                                            r"coordinate of 41.7 m is more than 3 m from the "
                                            r"origin; these are metres \(millimetres"):
        load_scenario(scenario_text="{patient: {p_VE: [-18.9, -41.7, 0.0]}}")


def test_fiducials_give_the_vertebra_pose():
    X = RigidTransform(RollPitchYaw(-1.5707963, 0.0, 0.35), [0.43776, 0.12648, 0.00831])
    fid_V = [[0.0, 0.0, 0.0], [0.03, 0.0, 0.0], [0.0, 0.04, 0.0], [0.0, 0.0, 0.02]]
    fid_W = [[float(v) for v in X @ np.array(p)] for p in fid_V]
    s = _phantom(f"{{patient: {{fiducials_V: {fid_V}, fiducials_W: {fid_W}}}}}")
    assert np.max(np.abs(vertebra_pose(s.patient).GetAsMatrix4() - X.GetAsMatrix4())) < 1e-9
    with pytest.raises(ScenarioError, match=r"patient: fiducials_V are collinear"):
        _phantom("{patient: {fiducials_V: [[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0]], "
                 "fiducials_W: [[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0]]}}")
    with pytest.raises(ScenarioError, match=r"patient: 2 fiducials: a rigid registration "
                                            r"needs at least 3"):
        _phantom("{patient: {fiducials_V: [[0, 0, 0], [0.01, 0, 0]], "
                 "fiducials_W: [[0, 0, 0], [0.01, 0, 0]]}}")


def test_bad_ct_and_plans_fail_at_preflight_with_what_and_where():
    with pytest.raises(ScenarioError, match=r"patient.ct = 'no.nii': CT 'no.nii': no such "
                                            "file or folder"):
        _phantom("{patient: {ct: no.nii}}")
    with pytest.raises(ScenarioError, match=r"patient.ct = 'phantom': the drill breaches the "
                                            r"cortex: its edge leaves the bone .* mm along the "
                                            r"plan, its axis .* mm; the wall comes .* at \("):
        _phantom("{patient: {d_V: [0.38, 0.92, 0.0]}}")  # 10 deg lateral of the pedicle axis
    with pytest.raises(ScenarioError, match=r"patient.layers given with patient.ct = "
                                            r"'phantom': the CT's density .* set patient.ct"):
        _phantom("{patient: {layers: [{name: cortical, thickness: 0.04, density: 0.5}]}}")
    with pytest.raises(ScenarioError, match=r"patient.ct = 'phantom': the plan's entry point "
                                            r"\(100.0, 0.0, 0.0\) mm in V is outside the CT "
                                            "volume"):
        _phantom("{patient: {p_VE: [0.1, 0.0, 0.0]}}")


def test_the_scene_shows_the_cts_bone_in_the_task_frame():
    s = _phantom()
    g = task_geometry(s)
    ar = vertebra_mesh(g, 2.0)
    surface = surface_V(s.patient)
    assert len(ar.faces) == len(surface.faces) and ar.is_watertight
    # The entry point is on the surface: in the task frame at the origin, scaled by k (the
    # surface's vertices are at most a 1 mm marching step apart).
    assert np.min(np.linalg.norm(ar.vertices, axis=1)) < 2.0 * 1e-3
    assert ar.volume == pytest.approx(surface.volume * 8.0, rel=1e-9)


def test_drilling_the_phantom_thrust_peaks_at_the_cortex_and_falls_in_cancellous_bone():
    s = _phantom("{protocol: {duration: 6.0, distraction_duration: 0.0}}")
    logs, _ = run_trial(s)
    depth, thrust = 1e3 * logs["depth"][:, 0], logs["thrust"][:, 0]
    cortex = (depth > 0.0) & (depth < 1.5)
    cancellous = (depth > 2.2) & (depth < 3.2)
    assert cancellous.sum() > 50  # the drill got there
    peak = thrust[cortex].max()
    assert 1e3 * logs["depth"][np.argmax(np.where(cortex, thrust, 0.0)), 0] < 1.5
    assert np.median(thrust[cancellous]) < 0.75 * peak


def test_the_default_patient_is_the_phantom_down_its_left_pedicle():
    p = load_scenario().patient
    entry, d = phantom.default_plan()
    assert p.ct == "phantom"
    np.testing.assert_allclose(p.p_VE, entry, atol=1e-6)
    np.testing.assert_allclose(p.d_V, d, atol=1e-6)


def test_a_far_cortex_fault_cuts_the_ct_profile_short_with_the_entry_cortex():
    s = _phantom("{faults: [{kind: far_cortex, size: 0.02}]}")
    bone = bone_layers(s.patient, s.protocol.target_depth)
    end, thickness, density = entry_cortex(bone)
    # The phantom's 1 mm shell, after the scanner blur, behind a little soft tissue.
    assert 0.0005 <= thickness <= 0.002 and end <= 0.003 and density > 0.36
    world = world_scenario(s)
    layers = world.patient.layers
    assert world.patient.ct == "" and s.patient.ct == "phantom"
    assert sum(layer.thickness for layer in layers) == pytest.approx(0.02, abs=1e-12)
    assert layers[-1].name == "far_cortical"
    assert (layers[-1].thickness, layers[-1].density) == pytest.approx((thickness, density))
    kept = layers[:-1]
    assert [(x.name, x.density) for x in kept] == [(x.name, x.density) for x in bone[:len(kept)]]
    with pytest.raises(ScenarioError, match=r"faults\[0\].size = 0.001 m: the far cortex must "
                                            r"end past the entry cortex \(0.00"):
        _phantom("{faults: [{kind: far_cortex, size: 0.001}]}")
