"""DeepSpatial (thesis ch.5-6): RGB-D + detector -> tokens -> tracking -> prediction.

Modules (thesis section → module): RGB-D and trajectory input (``_io``), egomotion from
visual odometry or given poses (``_egomotion``, ch.6 §II-B.1), trajectory metrics ATE/RPE
(``_trajectory``; KITTI/EuRoC readers ``_traj_io``, figures ``_traj_plot``), the YOLO
detector on onnxruntime and the darknet importer (``_detector``, ``_darknet``), lexical
analysis — tokens (``_lexical``, ch.6 eq.1-5),
syntax analysis with both thesis matchers (``_syntax``, eq.6-8 corrected), our Kalman
tracker (``_tracker``), prediction and collision alerts (``_prediction``, eq.9-10
corrected), CLEAR-MOT / IDF1 / identity events (``_metrics``), HOTA (``_hota``), videos
and top views of a run (``_video``).

Names are imported lazily (PEP 562), so ``from ds_jax.spatial import YoloDetector`` works
without JAX installed (the Jetson edge path); the JAX parts load on first use.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "_egomotion": (
        "DEFAULT_ODOMETRY", "Egomotion", "OdometryConfig", "OdometryError", "OdometryTrack",
        "RelativePose", "odometry_sequence", "pose_change", "relative_pose", "se3_exp",
        "se3_log", "so3_exp", "so3_log", "velocities_from_poses", "velocities_from_trajectory"),
    "_io": (
        "INTRINSICS_PRESETS", "Frame", "Intrinsics", "RGBDSequence", "Trajectory", "associate",
        "check_frame", "matrix_to_quaternion", "open_redwood", "open_rgbd", "open_tum_rgbd",
        "pose_matrix", "quaternion_to_matrix", "read_frame", "read_redwood_log",
        "read_tum_list", "read_tum_trajectory", "write_redwood_log", "write_tum_trajectory"),
    "_trajectory": (
        "DELTA_UNITS", "ErrorStats", "POSE_RELATIONS", "TrajectoryError",
        "associate_trajectories", "ate", "rotation_angle", "rpe", "rpe_pairs",
        "umeyama_alignment"),
    "_traj_io": (
        "TRAJECTORY_FORMATS", "detect_trajectory_format", "read_euroc_trajectory",
        "read_kitti_trajectory", "read_trajectory"),
    "_traj_plot": ("plot_trajectory_error",),
    "_detector": ("YoloDetector", "Detections", "nms", "decode_darknet", "load_names"),
    "_darknet": ("darknet_to_onnx", "parse_cfg", "read_weights"),
    "_lexical": ("Tokens", "lexical_analysis", "lexical_from_detections", "lexical_tokens",
                 "lexical_core", "rgb_to_grey"),
    "_syntax": (
        "ALIVE_CLASSES", "CH5_MATCHER", "CH6_MATCHER", "COCO_NAMES", "DYNAMIC_CLASSES",
        "MatcherParams", "SyntaxResult", "SyntaxState", "camera_motion_to_sensor",
        "camera_to_sensor", "is_alive", "is_dynamic", "sensor_motion", "syntax_analysis",
        "syntax_core", "syntax_init", "syntax_scan_core", "syntax_sequence", "syntax_step"),
    "_tracker": (
        "DEFAULT_TRACKER", "TrackOutput", "TrackState", "TrackerParams", "greedy_assign",
        "track", "track_step", "tracker_core", "tracker_init", "tracker_scan_core",
        "tracker_step"),
    "_prediction": (
        "CH5_HORIZONS", "DEFAULT_HORIZONS", "DEFAULT_PREDICTION", "Anticipation", "Prediction",
        "PredictionParams", "anticipation", "displacement", "predict", "predict_positions",
        "prediction_core", "sensor_future"),
    "_scene": (
        "DEFAULT_DETECTOR", "DetectorModel", "Furniture", "Rendered", "RobotPath", "Scene",
        "SimDetections", "Truth", "WalkPath", "Walker", "ballistic_path", "camera_pose",
        "check_scene", "default_intrinsics", "depth_noise", "detections_core",
        "detections_from_truth", "make_scene", "office_circuit", "pixel_rays", "random_scene",
        "render", "render_core", "render_view", "robot_path", "robot_pose", "sensor_velocity",
        "simulate_detections", "still_robot", "timed_path", "walk_path", "walker_state"),
    "_stream": (
        "KalmanTracker", "SensorMotion", "StreamSummary", "SyntaxTracker", "SyntheticSequence",
        "TokenTracks", "Tracker", "frame_tokens", "iter_sequence", "make_tracker", "read_jsonl",
        "run_sequence", "token_records"),
    "_video": ("VideoWriter", "annotate", "compose", "top_view", "write_video"),
    "_metrics": (
        "MOTData", "MOTEvents", "MOTSummary", "evaluate_mot", "iou_matrix", "mot_metrics",
        "read_mot", "tokens_without_velocity", "write_mot", "write_mot_events"),
    "_hota": ("HOTA_ALPHAS", "HOTA_SCORES", "HOTAResult", "combine_hota"),
}
_WHERE = {name: mod for mod, names in _EXPORTS.items() for name in names}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module 'ds_jax.spatial' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{mod}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
