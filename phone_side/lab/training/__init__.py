"""Training the policy with the paper's loss, loading pretrained backbones, and exporting the
result for phones and ONNX Runtime."""
