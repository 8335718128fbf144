"""Deployment: a policy outside Python's learning stack. :mod:`agents.deploy.onnx_policy` runs an
exported ONNX policy with numpy and onnxruntime alone (what a robot's controller loads);
:mod:`agents.deploy.replay` checks it against a saved episode of the torch policy."""
