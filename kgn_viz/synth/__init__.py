"""Stage 1b, generated data: pybullet scenes of primitive shapes with grasp labels.

Takes a seed and a mode (single / multi); gives ``RGBDFrame``s with ``GroundTruth`` and the
dataset folders training and evaluation read.

- shapes.py: the six primitive shapes (random parameters, trimesh meshes)
- grasp_families.py: closed-form grasp families per shape, in the object frame
- cameras.py: where the generator's cameras look from; pybullet's projection and depth buffer in OpenCV terms
- scene.py: settle objects on a table, render RGB-D views, ground-truth grasps per view
- realism.py: clutter, lighting and texture randomisation; depth_sensor.py: a structured-light depth noise model
- dataset.py: the folder layout written by ``kgn-viz generate`` (splits, scenes, views)
- generate.py: ``generate_dataset``: many scenes on a backend (local processes or Ray), resumable
"""
