"""A trained run's net on torch behind the policy interface; offline evaluation also feeds it
preprocessed batches (`predict_tensors`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from fusionnav.data.transforms import InputConfig, check_modality, preprocess
from fusionnav.errors import UserError
from fusionnav.models import FusionNet
from fusionnav.train.run_config import RunConfig


class TorchPolicy:
    """A trained net (torch backend) behind the sensor-frame interface."""

    def __init__(
        self, model: FusionNet, input_config: InputConfig, modality: str = "fused", run_config: RunConfig | None = None
    ):
        self.model = model.eval()
        self.input_config = input_config
        self.modality = check_modality(modality)
        self.run_config = run_config  # None for a net that no run directory holds

    @classmethod
    def from_run(cls, run_dir: str | Path, modality: str | None = None) -> TorchPolicy:
        """Load a finished run; `modality` zeroes an input at run time (sensor failure), default the run's own."""
        from fusionnav.train.checkpoint import load_run

        model, input_config, config = load_run(run_dir)
        bad = [name for name, tensor in model.state_dict().items() if not torch.isfinite(tensor).all()]
        if bad:
            raise UserError(
                f"{run_dir} holds NaN or infinite weights ({bad[0]}{' and others' if len(bad) > 1 else ''}); "
                "its training diverged: train it again with a lower --lr"
            )
        return cls(model, input_config, modality or config.modality, config)

    @property
    def name(self) -> str:
        return self.run_config.model_name if self.run_config else type(self.model).__name__

    @property
    def backend(self) -> dict:
        """What runs the net, as trials.json records it."""
        return {"name": "torch", "graph": "float32", "threads": torch.get_num_threads()}

    @torch.inference_mode()
    def predict_tensors(self, color: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """Preprocessed batches (B, 3, h, w), (B, 1, h, w) -> angular velocity (B,) rad/s."""
        return self.model(color, depth)

    def __call__(self, color: np.ndarray, depth: np.ndarray, depth_scale_m: float = 0.001) -> float:
        color_t, depth_t = preprocess(color, depth, depth_scale_m, self.input_config, self.modality)
        return float(self.predict_tensors(color_t[None], depth_t[None])[0])
