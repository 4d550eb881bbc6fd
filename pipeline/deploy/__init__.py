"""Deployment: registered policy -> verified bundle (TorchScript, ONNX) -> onboard controller on a CAN bus."""
