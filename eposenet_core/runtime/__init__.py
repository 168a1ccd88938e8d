"""Loading and running model files (ONNX without torch, checkpoints and TorchScript with it), their
shared vocabulary, preprocessing, retrieval, uncertainty and camera mounting: what the node needs."""
