"""Gaze as data: the headset sample's layout, fixation segmentation and its filters, eye models,
the scene looked at."""

from ortho_drake.framework.exports import lazy_exports

# Each module, what it holds and its public names (each imported on first use).
EXPORTS = {
    # Synthetic eye-tracker recordings from published eye-movement statistics, with ground truth
    "eye_movements": (
        "EyeRecording", "simulate_eye", "pink_noise", "record",
    ),
    # Online fixation segmentation and the attention level
    "fixation": (
        "checked_sample", "most_likely_component", "two_means_start", "OnlineFixationSegmenter",
        "IvtSegmenter", "without_filters", "FixationPipeline", "segment_fixations",
        "AttentionLevel", "allocation_weight",
    ),
    # How far any per-sample classifier gets on labelled recordings: a bound for the pipeline
    "fixation_bound": (
        "features", "pipeline_columns", "participant", "bound", "coder_agreement",
    ),
    # How well the fixation pipeline finds fixations in eye data it was not tuned on
    "fixation_evaluation": (
        "kappa", "variants", "table", "format_table", "data_table", "format_data_table",
        "markdown_table", "number_list", "rate_list",
    ),
    # The event filters around the fixation classifier, as streaming stages (Olsen 2012)
    "fixation_filters": (
        "Sample", "GapFill", "MovingMedian", "MergeAndDiscard",
    ),
    # A fixation pipeline in a process of its own, for a run paced at real time
    "pipeline_process": (
        "PipelineProcess",
    ),
    # How a simulated participant looks
    "gaze_behavior": (
        "perturb", "GazeBehavior",
    ),
    # Hand-labelled eye recordings, and how well a fixation detector agrees with their coders
    "labelled_recordings": (
        "RecordingError", "LabelledRecording", "read_coder_file", "load_recordings",
        "headset_view", "stimulus_means", "score", "recording_kappa", "one_class_labellings",
        "one_class_note",
    ),
    # The eye tracker's sample
    "sample": (
        "sample_period", "placeholder_sample", "direction_from_quaternion", "make_sample",
        "sample_ray",
    ),
    # The AR-haptic scene and the room
    "scene": (
        "label_id", "is_surgery", "vertebra_mesh", "path_mesh", "drill_parts", "drill_mesh",
        "SceneObject", "GazeScene", "LabelledRayCaster",
    ),
}
__all__ = sorted(name for names in EXPORTS.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
