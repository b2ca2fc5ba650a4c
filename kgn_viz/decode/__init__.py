"""Stage 3, decode: cached ``RawOutputs`` + the frame -> ``Grasps``.

Takes the network's outputs (or ground truth encoded as outputs) and ``DecodeParams``; gives
6-DoF grasps in the camera frame with their keypoints, scores and per-rule counts. The steps
and their order are listed once, in pipeline.py's docstring.

- pipeline.py: the decode steps in order (``decode``), the per-frame geometry they share, encoded labels
- original.py: steps 1-4 for an original KGN network, by the original code's rules
- pnp.py: OpenCV PnP solvers (which solver takes which keypoint set) and a batch solve
- refine.py: depth refinement of a grasp's range along its camera ray
- workspace.py: the table plane fit and the workspace filter
- collision.py: the collision check against the table plane and the observed surface
- level.py: levelling low grasps (nearly top-down made top-down, closing axes rolled into the table) before the collision check
- centering.py: centring narrow grasps on what lies between their fingers before the collision check
- occlusion.py: clearance against the occluded space behind observed surfaces and the frame's depth noise, and the width and turn repairs
- score.py: a learned trial-success score of decoded grasps (geometric features, a small JSON model)
- execution.py: execution filters (approach cone, workspace box, object mask, width range), each rule counted
"""
