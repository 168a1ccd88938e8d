"""The error every model-file loader raises, importable without torch (the ONNX node path)."""


class CheckpointError(RuntimeError):
    """A model file (checkpoint, ONNX or TorchScript) that is missing, truncated, tampered with,
    of another kind, or not allowed."""
