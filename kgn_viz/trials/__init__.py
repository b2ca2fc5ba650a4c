"""Stage 4b, trials: does a grasp hold? Simulated grasp trials in pybullet.

Takes a generated scene and grasps; gives per-grasp outcomes (success, collision on approach,
slip, ...) and the simulated success rate.

- world.py: one trial: the hand approaches, closes, lifts, shakes (pybullet physics)
- evaluate.py: trials for every grasp of a view and their pooled success rate (SSR)
"""

MAX_TRIALS_PER_VIEW = 20  # default trials per view and grasp set (here, not in evaluate.py: the CLI reads it without pybullet)

# Physics settings of a trial (time step in s, constraint solver iterations per step), by name. "vgn" is VGN's and the
# default: outcomes there agree with 1/480 s x 150 (docs/eval/trial_physics_rule.txt); "fast" is about 5x cheaper and
# slips grasps a millimetre or a degree off a thin stick's label that finer physics holds (the SSR before 23 Dec).
PHYSICS = {"vgn": (1.0 / 240.0, 150), "fast": (1.0 / 120.0, 30)}
DEFAULT_PHYSICS = "vgn"
