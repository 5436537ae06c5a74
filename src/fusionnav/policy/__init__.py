"""A policy maps raw sensor frames to an angular velocity: the one interface every consumer uses.

    interface.py     `Policy`: what the simulator, the ROS node and the direct runtime call
    torch_policy.py  `TorchPolicy`: a run directory's net on torch
    onnx_policy.py   `OnnxPolicy`: an exported `.onnx` file on ONNX Runtime, NumPy around it, no torch
    loading.py       `load_policy`: a run directory or an `.onnx` file -> the right backend

Importing this package imports no torch; only loading a run directory does.
"""

from fusionnav.policy.interface import Policy
from fusionnav.policy.loading import load_policy, parse_onnx_providers, set_torch_threads

__all__ = ["Policy", "load_policy", "parse_onnx_providers", "set_torch_threads"]
