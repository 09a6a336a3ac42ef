"""Trained model → ONNX, fixed-point parameters, C header and kernel, Cortex-M build, manifest."""
