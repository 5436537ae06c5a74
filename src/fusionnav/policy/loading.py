"""Which backend a path gets: a run directory runs on torch, an exported `.onnx` file on ONNX Runtime."""

from __future__ import annotations

import sys
from pathlib import Path

from fusionnav.errors import UserError
from fusionnav.policy.interface import Policy


def load_policy(
    path: str | Path, modality: str | None = None, onnx_providers: list[str] | None = None, onnx_threads: int = 2
) -> Policy:
    """A policy from a run directory (torch; its threads are torch's global setting, see
    `set_torch_threads`) or an exported `.onnx` file (ONNX Runtime with `onnx_threads` threads, on
    `onnx_providers` in order of preference, default the CPU). The ONNX path imports no torch."""
    path = Path(path)
    if path.suffix == ".onnx":
        from fusionnav.policy.onnx_policy import OnnxPolicy

        return OnnxPolicy(path, modality=modality, threads=onnx_threads, providers=onnx_providers)
    if onnx_providers:
        raise UserError(
            f"ONNX Runtime providers were given but {path} is a run directory (torch); "
            "pass the .onnx file that 'fusionnav export RUN' wrote"
        )
    from fusionnav.policy.torch_policy import TorchPolicy

    return TorchPolicy.from_run(path, modality)


def parse_onnx_providers(text: str | None) -> list[str] | None:
    """A comma-separated provider list (`--onnx-providers`, the ROS param `~onnx_providers`), or None for the default."""
    names = [name.strip() for name in (text or "").split(",") if name.strip()]
    return names or None


def set_torch_threads(threads: int) -> None:
    """Torch's intra-op thread count, for torch policies in this process. A no-op when torch was
    never imported (an ONNX policy sets its own threads), so the ONNX path stays torch-free."""
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(threads)
