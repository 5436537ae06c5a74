"""From a trained run to a deployable file: ONNX export (onnx_export.py), the graph rewrites that
make it fast on a CPU (quantize.py) and the parity check against torch that every written file
passed (parity.py). Needs torch; the file it writes runs without it (`fusionnav.policy.onnx_policy`).
trial_policy.py picks the backend closed-loop trials drive on and keeps a run's export for them,
importing torch only to export."""
