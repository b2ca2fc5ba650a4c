"""Stage 4b, trials: does a grasp hold? Simulated grasp trials in pybullet.

Takes a generated scene and grasps; gives per-grasp outcomes (success, collision on approach,
slip, ...) and the simulated success rate.

- world.py: one trial: the hand approaches, closes, lifts, shakes (pybullet physics)
- evaluate.py: trials for every grasp of a view and their pooled success rate (SSR)
"""

MAX_TRIALS_PER_VIEW = 20  # default trials per view and grasp set (here, not in evaluate.py: the CLI reads it without pybullet)
