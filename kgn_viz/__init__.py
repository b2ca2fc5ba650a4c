"""kgn-viz: inspect and debug Keypoint-GraspNet 6-DoF grasp predictions."""

from kgn_viz.types import DecodeParams, Detections, FrameError, Grasps, GroundTruth, RawOutputs, RGBDFrame

__all__ = ["DecodeParams", "Detections", "FrameError", "Grasps", "GroundTruth", "RawOutputs", "RGBDFrame"]
__version__ = "0.1.0"
