"""Stage 2, the network: ``RGBDFrame`` -> ``RawOutputs`` (per-pixel head outputs, cached).

Takes a frame and a checkpoint; gives the heads' outputs the decode reads. The network runs
once per frame; every decode setting re-reads its cached outputs.

- model.py: the compact KGN network shipped in ``assets/`` (plain PyTorch) and its input preparation
- depth_range.py: the depth working range applied to the input in training and at inference
- targets.py: training targets and the KGN losses; train.py: the training loop
- predictor.py: load a checkpoint and run the network on a frame (PyTorch or ONNX Runtime)
- onnx.py: ONNX export and the ONNX Runtime session
"""
