"""Scenario loading, dumping and validation (one test per rule)."""

import math
import re
from pathlib import Path

import pytest

from ortho_drake.config.scenario import (
    LcmGazeDriver,
    LcmUr5Driver,
    NetFtDriver,
    OmegaSdkDriver,
    Scenario,
    ScenarioError,
    SimUr5,
    dump_scenario,
    load_scenario,
    scenario_names,
    with_overrides,
)

ROOT = Path(__file__).resolve().parents[1]


def test_defaults_are_table_one():
    s = Scenario()
    assert (s.haptic.k_x, s.haptic.k_y, s.haptic.k_z_max) == (1000.0, 1000.0, 50.0)
    assert s.haptic.D == [10.0, 10.0, 50.0]
    assert s.haptic.v_drill == 0.001
    assert s.attention.T == 2.0
    assert (s.attention.alpha0, s.attention.alpha1) == (0.1, 0.9)
    assert s.map.k_scale == 3.0
    assert s.haptic.period == 0.001  # 1 kHz interaction controller


def test_dump_then_load_round_trips():
    s = load_scenario(scenario_text="{seed: 7, haptic: {k_x: 800.0}, hand: {tremor_rms: 0.1}}")
    text = dump_scenario(s)
    again = load_scenario(scenario_text=text)
    assert dump_scenario(again) == text
    assert again.haptic.k_x == 800.0 and again.seed == 7


def test_every_named_scenario_in_diagrams_loads():
    path = ROOT / "diagrams" / "scenarios.yaml"
    names = scenario_names(path)
    assert "emulated_hardware" in names and len(names) >= 3
    for name in names:
        load_scenario(path, name)


def test_devices_are_chosen_by_tag_and_a_tagged_override_keeps_the_files_fields(tmp_path):
    s = load_scenario(scenario_text="{hardware: {ur5: !LcmUr5Driver {expire_sec: 0.2}, "
                                    "ft: !NetFtDriver {port: 5000}, gaze: !LcmGazeDriver {}, "
                                    "omega: !OmegaSdkDriver {}}}")
    h = s.hardware
    assert (type(h.ur5), type(h.ft), type(h.gaze), type(h.omega)) == (
        LcmUr5Driver, NetFtDriver, LcmGazeDriver, OmegaSdkDriver)
    assert (h.ur5.expire_sec, h.ft.port, h.ur5.command_stop_limit) == (0.2, 5000, 5)
    assert h.any_real() and not Scenario().hardware.any_real()
    assert isinstance(Scenario().hardware.ur5, SimUr5)
    # A dump carries the tags and reads back the same devices.
    again = load_scenario(scenario_text=dump_scenario(s))
    assert again.hardware == h
    # Over a file's driver, the tagged override changes one field and keeps the rest.
    f = tmp_path / "s.yaml"
    f.write_text("lab:\n  hardware:\n    ur5: !LcmUr5Driver {lcm_url: 'udpm://239.255.76.67:"
                 "7667?ttl=1', expire_sec: 0.3}\n    ft: !NetFtDriver {address: 10.0.0.2}\n")
    s = load_scenario(f, "lab", "{hardware: {ur5: !LcmUr5Driver {expire_sec: 0.25}}}")
    assert (s.hardware.ur5.lcm_url, s.hardware.ur5.expire_sec) == (
        "udpm://239.255.76.67:7667?ttl=1", 0.25)
    assert s.hardware.ft.address == "10.0.0.2"
    # Untagged, a device is the simulated one: over the file's driver that is refused, since it
    # would quietly simulate the device the file made real.
    with pytest.raises(ScenarioError, match=re.escape(
            "scenario text: hardware.ur5 without a tag is the simulated device, but the scenario "
            "it overrides has !LcmUr5Driver: write ur5: !LcmUr5Driver {...}")):
        load_scenario(f, "lab", "{hardware: {ur5: {ack_timeout: 0.2}}}")
    # Dotted overrides over a real device are merged the same way, so refused the same way.
    real = load_scenario(scenario_text="{hardware: {gaze: !LcmGazeDriver {}}}")
    with pytest.raises(ScenarioError, match=re.escape(
            "overrides: hardware.gaze without a tag is the simulated device, but the scenario "
            "it overrides has !LcmGazeDriver")):
        with_overrides(real, {"hardware.gaze.timeout": 0.3})
    # The simulated streams are watched with their own timeouts (faults can age them).
    s = load_scenario(scenario_text="{hardware: {ft: {timeout: 0.02}, ur5: {ack_timeout: 0.2}}}")
    assert (s.hardware.ft.timeout, s.hardware.ur5.ack_timeout) == (0.02, 0.2)
    assert not s.hardware.any_real()


@pytest.mark.parametrize("text, message", [
    # Today's spelling of the old one, in one line, with the fields that came with it.
    ("{hardware: {ur5: {driver: lcm, lcm_url: 'udpm://239.255.76.67:7667?ttl=0'}}}",
     "hardware.ur5.driver = 'lcm' is the old spelling: the driver is chosen by a YAML tag now, "
     "write ur5: !LcmUr5Driver {lcm_url: 'udpm://239.255.76.67:7667?ttl=0'}"),
    ("{hardware: {ft: {driver: netft, port: 49152}}}",
     "write ft: !NetFtDriver {port: 49152}"),
    ("{hardware: {gaze: {driver: lcm}}}", "write gaze: !LcmGazeDriver {}"),
    ("{hardware: {omega: {driver: sdk}}}", "write omega: !OmegaSdkDriver {}"),
    ("{hardware: {ur5: {driver: sim}}}", "write ur5: !SimUr5 {}"),
    ("{hardware: {ur5: {driver: ros}}}", "write ur5: one of !SimUr5, !LcmUr5Driver"),
    # A driver's fields without its tag, an unknown tag, a field the tagged kind lacks.
    ("{hardware: {ur5: {expire_sec: 0.2}}}",
     "hardware.ur5: ['expire_sec'] without a tag are fields of !LcmUr5Driver, and an untagged "
     "ur5 is !SimUr5: write ur5: !LcmUr5Driver {...}"),
    ("{hardware: {ur5: {status_timeoot: 0.2}}}",
     "hardware.ur5.status_timeoot: unknown key (did you mean 'status_timeout'?"),
    ("{hardware: {gaze: !Hl2ss {}}}",
     "hardware.gaze: !Hl2ss is not a kind of gaze (one of !SimGaze, !LcmGazeDriver, "
     "!Hl2ssGazeDriver)"),
    ("{hardware: {ft: !NetFtDriver {adress: 10.0.0.2}}}",
     "hardware.ft.adress: unknown key (did you mean 'address'"),
    ("{hardware: {ur5: !LcmUr5Driver {}}}",
     "hardware.ur5 = !LcmUr5Driver with hardware.ft = !SimFt: the arm, the bone and the sensor "
     "are one world"),
    ("{hardware: {ur5: !LcmUr5Driver 3}}", "the tag !LcmUr5Driver must be on a mapping"),
])
def test_a_device_in_the_old_spelling_or_mistagged_is_refused_with_the_fix(text, message):
    with pytest.raises(ScenarioError, match=re.escape(message)):
        load_scenario(scenario_text=text)


def test_file_then_text_override_order(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("a: {haptic: {k_x: 900.0, k_y: 900.0}}\n")
    s = load_scenario(f, "a", "{haptic: {k_y: 700.0}}")
    assert (s.haptic.k_x, s.haptic.k_y) == (900.0, 700.0)


def test_missing_scenario_name_is_named(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("a: {}\n")
    with pytest.raises(ScenarioError, match="'b' not in"):
        load_scenario(f, "b")


@pytest.mark.parametrize("text, match", [
    ("{haptic: {kx: 1.0}}", r"haptic\.kx: unknown key"),
    ("{bogus: 1}", r"bogus: unknown key"),
    ("{haptic: {k_x: abc}}", r"haptic\.k_x = 'abc': expected a number"),
    ("{seed: 1.5}", r"seed = 1\.5: expected an integer"),
    ("{haptic: {D: [1, 2, x]}}", r"haptic\.D\[2\] = 'x': expected a number"),
    ("{haptic: 3}", r"haptic: expected a mapping"),
    ("{device: {gravity_compensation: 2}}", r"device\.gravity_compensation = 2: expected true"),
    ("{simulator: {max_step_size: fast}}", r"simulator\.max_step_size = 'fast'"),
])
def test_unknown_keys_and_wrong_types_name_the_field(text, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario(scenario_text=text)


@pytest.mark.parametrize("text, match", [
    ("{attention: {alpha0: 0.9, alpha1: 0.9}}", r"attention\.alpha0 = 0\.9 must be < attention"),
    ("{attention: {alpha0: 0.95}}", r"attention\.alpha0 = 0\.95 must be <"),
    ("{attention: {T: 0.0}}", r"attention\.T = 0\.0: must be > 0"),
    ("{attention: {T: -1.0}}", r"attention\.T = -1\.0: must be > 0"),
    ("{haptic: {k_x: -1.0}}", r"haptic\.k_x = -1\.0: must be >= 0"),
    ("{haptic: {k_y: -5.0}}", r"haptic\.k_y = -5\.0: must be >= 0"),
    ("{haptic: {k_z_max: 0.0}}", r"haptic\.k_z_max = 0\.0: must be > 0"),
    ("{haptic: {D: [10, -1, 50]}}", r"haptic\.D\[1\] = -1\.0: must be > 0"),
    ("{haptic: {D: [10, 50]}}", r"haptic\.D = \[10\.0, 50\.0\]: must have 3 elements"),
    ("{map: {k_scale: 0.0}}", r"map\.k_scale = 0\.0: must be > 0"),
    ("{haptic: {v_drill: 0.0}}", r"haptic\.v_drill = 0\.0: must be > 0"),
    ("{haptic: {v_drill: -0.001}}", r"haptic\.v_drill = -0\.001: must be > 0"),
    ("{haptic: {v_drill: .nan}}", r"haptic\.v_drill = nan: must be a finite number"),
    ("{haptic: {feedback_reduction: 1.5}}", r"haptic\.feedback_reduction = 1\.5: must be <= 1"),
    ("{haptic: {drilling_force_gain: -0.1}}", r"haptic\.drilling_force_gain = -0\.1"),
    ("{device: {max_force: 0.0}}", r"device\.max_force = 0\.0: must be > 0"),
    ("{device: {joint_lower: 1.0, joint_upper: 0.5}}", r"device\.joint_lower = 1\.0 must be <"),
    ("{device: {parallelogram: 0.05}}", r"device\.parallelogram = 0\.05 must be longer"),
    ("{hand: {grip_damping: -1.0}}", r"hand\.grip_damping = -1\.0: must be >= 0"),
    ("{hand: {tremor_band: [12.0, 8.0]}}", r"hand\.tremor_band = \[12\.0, 8\.0\]: must be incr"),
    ("{hand: {reaction_delay: 2.0}}", r"hand\.reaction_delay = 2\.0: must be <= 1"),
    ("{setting: robots}", r"setting = 'robots': must be one of"),
    ("{demo: {w_times: [0.0, 1.0], w_values: [1.0]}}", r"demo\.w_times \(2 entries\)"),
    ("{demo: {w_times: [0.0, 0.0], w_values: [1.0, 0.0]}}", r"demo\.w_times = .*increasing"),
    ("{demo: {w_values: [1.0, 2.0, 0.0]}}", r"demo\.w_values\[1\] = 2\.0: must be <= 1"),
    ("{simulator: {max_step_size: 0.0}}", r"simulator\.max_step_size = 0\.0: must be > 0"),
    ("{protocol: {target_depth: 0.0}}", r"protocol\.target_depth = 0\.0: must be > 0"),
    ("{protocol: {distraction_onset: soon}}", r"protocol\.distraction_onset = 'soon'"),
    ("{protocol: {distraction_duration: 130.0}}",
     r"protocol\.distraction_duration = 130\.0 s is not shorter than the task"),
    ("{protocol: {distraction_onset: time, distraction_start: 110.0}}",
     r"distraction_start \+ distraction_duration = 130\.0 s ends after the task"),
    ("{protocol: {distraction_depth: 0.03}}", r"protocol\.distraction_depth = 0\.03 m is not"),
    ("{segmenter: {poll_rate: 20.0}}", r"segmenter\.poll_rate = 20\.0 Hz must be >="),
    ("{segmenter: {median_window: 4}}", r"segmenter\.median_window = 4: must be an odd"),
    ("{segmenter: {median_window: 0}}", r"segmenter\.median_window = 0: must be an odd"),
    ("{segmenter: {gap_fill: 0.5}}", r"segmenter\.gap_fill = 0\.5 s must be <= "
                                     r"segmenter\.max_gap = 0\.3 s"),
    ("{segmenter: {speed_window: 0.5}}", r"segmenter\.speed_window = 0\.5: must be <= 0\.2"),
    ("{segmenter: {min_fixation: -0.01}}", r"segmenter\.min_fixation = -0\.01: must be >= 0"),
    ("{segmenter: {min_samples: 1}}", r"segmenter\.min_samples = 1: must be >= 2"),
    ("{eye_tracker: {rate: 0.0}}", r"eye_tracker\.rate = 0\.0: must be > 0"),
    ("{gaze: {target_weights: [0, 0, 0]}}", r"gaze\.target_weights = .*must not all be 0"),
    ("{scene: {mesh_subdivisions: 9}}", r"scene\.mesh_subdivisions = 9: must be in"),
])
def test_out_of_range_values_name_field_and_value(text, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario(scenario_text=text)


def test_valid_edge_values_are_accepted():
    s = load_scenario(scenario_text="{haptic: {k_x: 0.0, drilling_force_gain: 0.0}, "
                                    "attention: {alpha0: 0.0, alpha1: 1.0}}")
    assert s.haptic.k_x == 0.0 and math.isclose(s.attention.alpha1, 1.0)
