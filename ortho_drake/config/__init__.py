"""What a run is made of: the scenario schema and its loading, the tool, the shipped files."""

from ortho_drake.framework.exports import lazy_exports

# Each module, what it holds and its public names (each imported on first use).
EXPORTS = {
    # Files the package ships (``ortho_drake/data/``) and how a path given by a user finds them
    "resources": (
        "MissingFileError", "find_file", "project_version",
    ),
    # Scenario configuration
    "scenario": (
        "ScenarioError", "HapticControllerConfig", "AttentionConfig", "SegmenterConfig",
        "EyeTrackerConfig", "GazeBehaviorConfig", "MapConfig", "RobotConfig", "BoneLayer",
        "PatientConfig", "FtSensorConfig", "ToolConfig", "SceneConfig", "DeviceConfig",
        "HandConfig", "ProtocolConfig", "Spread", "PopulationConfig", "DemoConfig", "SafetyConfig",
        "FaultConfig", "Ur5Stream", "SimUr5", "LcmUr5Driver", "EmulatorConfig", "FtStream", "SimFt",
        "NetFtDriver", "SimOmega", "OmegaSdkDriver", "GazeStream", "SimGaze", "LcmGazeDriver",
        "Hl2ssGazeDriver",
        "OperatorConfig", "HardwareConfig", "is_simulated", "Scenario", "validate",
        "check_depth_in_bone", "TaggedMapping", "UniqueKeyLoader", "scenario_names",
        "load_scenario", "dump_scenario", "with_overrides",
    ),
    # The tool on the F/T sensor as the controller knows it
    "tool": (
        "ToolParameters", "read_calibration", "tool_parameters",
    ),
}
__all__ = sorted(name for names in EXPORTS.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
