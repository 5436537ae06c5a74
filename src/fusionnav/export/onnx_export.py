"""ONNX export of a trained run, written only after the parity check against torch on real frames.

Three choices make the exported graph fast at batch 1 on a CPU, and each is verified by the
parity check rather than trusted:

- **Fused preprocessing.** When the camera's frame size is a whole multiple of the net's input
  size (640x360 -> 160x90), what `fusionnav.data.transforms.preprocess` does (for whole multiples
  the area resize is a block mean and the nearest resize a strided pick) is split between
  `fusionnav.policy.onnx_policy.frame_step` (integer steps in NumPy) and the start of the graph
  (`RawFrameNet`: block means, depth scaling). Other sizes get a graph on preprocessed tensors.
- **8-bit weights for the large fully connected layers** and **int8 convolutions where the net
  tolerates them** (`fusionnav.export.quantize`): each convolution's error is measured alone on
  half of the parity frames and they are taken least harmful first while the error stays within
  three quarters of the tolerance; the result must then pass on all the parity frames, or fewer
  rewrites are kept.

The file is read back by `fusionnav.policy.onnx_policy.OnnxPolicy`, which the parity check runs,
so what was checked is what the robot runs.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from fusionnav.atomic import atomic_path
from fusionnav.data.inputs import InputConfig, encode_depth
from fusionnav.errors import UserError
from fusionnav.export.parity import max_abs_error_radps, parity_frames
from fusionnav.export.quantize import (
    activation_maxima,
    choose_int8_convolutions,
    fold_batch_norm,
    int8_convolution_candidates,
    with_8bit_fully_connected,
    with_int8_convolutions,
)
from fusionnav.policy.onnx_policy import METADATA_KEY, RAW_FRAME_INPUTS, TENSOR_INPUTS, OnnxPolicy, inference_session
from fusionnav.policy.torch_policy import TorchPolicy
from fusionnav.train.run_config import weights_sha256

SELECTION_SHARE_OF_TOLERANCE = 0.75  # the int8 convolutions chosen must keep the error within this share


class RawFrameNet(nn.Module):
    """Raw sensor frames in (after `frame_step`), angular velocity out: `preprocess`'s steps as cheap
    graph operations, then the net.

    For frames `fh` x `fw` times the input size, `preprocess`'s area resize is the mean of each
    fh x fw block, and its nearest resize picks every fh-th row and fw-th column from the first.
    `frame_step` sums every fh rows and picks the depth pixels (with `depth_resize` "closest", each
    block's closest reading); the graph turns the row sums into block
    means with one small matrix product (fw pixels x 3 channels -> 3 means) and scales the depth.
    `export_onnx` checks the result against `preprocess` itself.
    """

    def __init__(self, model: nn.Module, input_config: InputConfig, frame_hw: tuple[int, int]):
        super().__init__()
        h, w = input_config.input_hw
        if frame_hw[0] % h or frame_hw[1] % w:
            raise ValueError(f"frames {frame_hw} are not a whole multiple of the input size {(h, w)}")
        self.model = model
        self.input_hw = (h, w)
        self.factors = (frame_hw[0] // h, frame_hw[1] // w)
        self.max_depth_m = float(input_config.max_depth_m)
        self.depth_encoding = input_config.depth_encoding
        self.floor_cut_over_max = input_config.floor_cut_over_max
        fh, fw = self.factors
        # (fw * 3, 3): sums each channel over fw pixels and scales the block sum to a [0, 1] mean
        block_mean = torch.eye(3).repeat(fw, 1) / (255.0 * fh * fw)
        self.register_buffer("block_mean", block_mean, persistent=False)

    def example_inputs(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        (h, w), fw = self.input_hw, self.factors[1]
        return (
            torch.zeros((1, h, w * fw * 3), dtype=torch.uint16),
            torch.zeros((1, h, w), dtype=torch.uint16),
            torch.tensor([0.001], dtype=torch.float32),
        )

    def forward(self, color_row_sums: torch.Tensor, depth: torch.Tensor, depth_scale_m: torch.Tensor) -> torch.Tensor:
        (h, w), fw = self.input_hw, self.factors[1]
        color = color_row_sums.float().reshape(h * w, fw * 3) @ self.block_mean  # (h * w, 3) block means
        color = color.reshape(1, h, w, 3).permute(0, 3, 1, 2)
        depth = depth.float() * (depth_scale_m / self.max_depth_m)
        depth = encode_depth(depth, self.depth_encoding, self.floor_cut_over_max)[:, None]  # (1, 1, h, w)
        return self.model(color, depth)


@dataclass
class ExportReport:
    path: Path
    frames_checked: int
    max_abs_error_radps: float
    raw_frames: bool  # the graph takes raw frames after `frame_step` and does the rest of the preprocessing
    frame_hw: tuple[int, int]
    quantized: bool  # the large fully connected layers have 8-bit weights
    quantized_max_abs_error_radps: float | None  # the 8-bit graph's error, when one was tried
    int8_convolutions: tuple[str, ...] = ()  # the convolutions that run in int8
    int8_candidates: int = 0  # convolutions that could have

    def format(self) -> str:
        where = (
            f"raw {self.frame_hw[0]}x{self.frame_hw[1]} frames, preprocessing fused: NumPy row sums, then the graph"
            if self.raw_frames
            else "preprocessed tensors in, preprocessing in Python"
        )
        weights = "8-bit fully connected weights" if self.quantized else "float32 weights"
        if self.int8_candidates:
            weights += f", {len(self.int8_convolutions)} of {self.int8_candidates} convolutions in int8"
        text = (
            f"wrote {self.path} ({where}; {weights}); parity on {self.frames_checked} dataset frames: "
            f"max abs error {self.max_abs_error_radps:.2e} rad/s vs torch"
        )
        if self.quantized_max_abs_error_radps is not None and not self.quantized:
            text += f" (8-bit weights were tried: {self.quantized_max_abs_error_radps:.2e} rad/s, over the tolerance)"
        return text


def export_onnx(
    run_dir: str | Path,
    out_path: str | Path | None = None,
    data_dir: str | Path | None = None,
    frames: int = 16,
    quantize: bool = True,
    tolerance_radps: float = 1e-3,
    preprocess_in_graph: bool = True,
    camera_hw: tuple[int, int] | None = None,
) -> ExportReport:
    """Export RUN's net to ONNX (default RUN/model.onnx) and check it against torch on dataset frames.

    The file is written only if its outputs are within `tolerance_radps` of torch's on every frame.
    `preprocess_in_graph=False` always gives a graph on preprocessed tensors, and so does a
    `camera_hw` (the frames it will get, height x width) other than the parity frames' size.
    """
    reference = TorchPolicy.from_run(run_dir)
    checked = parity_frames(reference.run_config, data_dir, frames)
    frame_hw = tuple(checked[0][0].shape[:2])
    h, w = reference.input_config.input_hw
    raw_frames = (
        preprocess_in_graph
        and tuple(camera_hw or frame_hw) == frame_hw
        and frame_hw[0] % h == 0
        and frame_hw[1] % w == 0
    )
    out_path = Path(out_path) if out_path else Path(run_dir) / "model.onnx"
    graph = _export_graph(reference, frame_hw, raw_frames)
    metadata = {
        "model": reference.name,
        "modality": reference.modality,
        "input": reference.input_config.to_json(),
        "raw_frames": raw_frames,
        "frame_hw": list(frame_hw),
        "weights_sha256": weights_sha256(run_dir),  # trials reuse the file while the run keeps these weights
    }
    expected = np.array([reference(c, d, s) for c, d, s in checked])

    every_frame, selection = range(len(checked)), range(0, len(checked), 2)

    def error_of(model_proto, frames=every_frame, quantized: bool = False, convolutions=()) -> float:
        """Max |output - torch's| over the parity frames numbered `frames`."""
        save_with_metadata(
            model_proto, {**metadata, "quantized": quantized, "int8_convolutions": len(convolutions)}, tmp
        )
        return max_abs_error_radps(OnnxPolicy(tmp, modality=reference.modality), checked, expected, frames)

    with atomic_path(out_path) as tmp:
        fp32_error = error_of(graph)
        if not fp32_error <= tolerance_radps:
            raise UserError(
                f"the ONNX export differs from torch by {fp32_error:.2e} rad/s "
                f"(tolerance {tolerance_radps:g}); nothing was written"
            )
        best, error, quantized, quantized_error, convolutions = graph, fp32_error, False, None, ()
        candidates = int8_convolution_candidates(graph) if quantize else {}
        smaller = with_8bit_fully_connected(graph) if quantize else None
        if smaller is not None:
            quantized_error = error_of(smaller, quantized=True)
            if quantized_error <= tolerance_radps:
                best, error, quantized = smaller, quantized_error, True
        if candidates:
            save_with_metadata(graph, {**metadata, "quantized": False, "int8_convolutions": 0}, tmp)
            feeder = OnnxPolicy(tmp, modality=reference.modality)  # feeds in the graph's own input format
            maxima = activation_maxima(
                graph,
                sorted({t for pair in candidates.values() for t in pair}),
                [feeder.feeds(*checked[i]) for i in selection],
                lambda probe: inference_session(probe.SerializeToString()),
            )

            def rewritten(names):
                graph_int8 = with_int8_convolutions(graph, {n: candidates[n] for n in names}, maxima)
                return (with_8bit_fully_connected(graph_int8) if quantized else None) or graph_int8

            chosen, _ = choose_int8_convolutions(
                list(candidates),
                lambda names: error_of(rewritten(names), selection, quantized, names),
                SELECTION_SHARE_OF_TOLERANCE * tolerance_radps,
            )
            while chosen:  # the choice was made on half the frames: it must hold on all of them
                candidate_error = error_of(rewritten(chosen), every_frame, quantized, chosen)
                if candidate_error <= tolerance_radps:
                    best, error, convolutions = rewritten(chosen), candidate_error, tuple(chosen)
                    break
                chosen = chosen[:-1]
        save_with_metadata(best, {**metadata, "quantized": quantized, "int8_convolutions": len(convolutions)}, tmp)
    return ExportReport(
        out_path,
        len(checked),
        error,
        raw_frames,
        tuple(frame_hw),
        quantized,
        quantized_error,
        convolutions,
        len(candidates),
    )


def _export_graph(reference: TorchPolicy, frame_hw: tuple[int, int], raw_frames: bool):
    h, w = reference.input_config.input_hw
    if raw_frames:
        module = RawFrameNet(fold_batch_norm(reference.model), reference.input_config, frame_hw).eval()
        example = module.example_inputs()
        names = list(RAW_FRAME_INPUTS)
    else:
        module = fold_batch_norm(reference.model)
        example = (torch.zeros((1, 3, h, w)), torch.zeros((1, 1, h, w)))
        names = list(TENSOR_INPUTS)
    with quiet_exporter():
        program = torch.onnx.export(
            module, example, input_names=names, output_names=["angular_velocity"], dynamo=True, verbose=False
        )
    return program.model_proto


@contextlib.contextmanager
def quiet_exporter():
    """The exporter prints progress and warnings meant for its developers; keep them off the user's screen."""
    torch_log = logging.getLogger("torch.onnx")
    level = torch_log.level
    torch_log.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            yield
    finally:
        torch_log.setLevel(level)


def save_with_metadata(model_proto, metadata: dict, path: Path) -> None:
    """Write `model_proto` with the settings `OnnxPolicy` reads back under `METADATA_KEY`."""
    import onnx

    del model_proto.metadata_props[:]
    entry = model_proto.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps(metadata)
    onnx.save(model_proto, str(path))
