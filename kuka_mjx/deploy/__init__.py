"""Using a trained policy outside training: policy format, rollouts, rendering, ONNX export, Gymnasium."""
