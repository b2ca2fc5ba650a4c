"""Stage 2, the network: ``RGBDFrame`` -> ``RawOutputs`` (per-pixel head outputs, cached).

Takes a frame and a checkpoint; gives the heads' outputs the decode reads. The network runs
once per frame; every decode setting re-reads its cached outputs.

- model.py: the compact KGN network shipped in ``assets/`` (plain PyTorch) and its input preparation
- depth_range.py: the depth working range applied to the input in training and at inference
- targets.py: training targets and the KGN losses; train.py: the training loop
- predictor.py: load a checkpoint and run the network on a frame (ONNX Runtime in int8 or float32, or PyTorch)
- onnx.py: ONNX export and the ONNX Runtime session
- int8.py: the int8 graph (static quantization calibrated on generated frames; the shipped one in ``assets/``)
- deform_conv.py: modulated deformable convolution (DCNv2's conventions) in plain torch, exported as ONNX DeformConv
- dla_dcn.py: the original KGN network (DLA-34 + DCN IDA-up, the original's state-dict names)
- original_checkpoint.py: read an original-format checkpoint safely; the variant from its keys; strict load
- original_decode.py: the original pipeline's preprocessing, decode and pose recovery, exactly
- original_onnx.py: the original network through ONNX Runtime, each DCN as ONNX's own DeformConv (opset 19)
- original_predictor.py: ``OriginalPredictor``, the shipped Predictor's interface for original checkpoints
"""
