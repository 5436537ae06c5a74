"""ONNX export of a trained run, checked against torch on real frames, and a policy on ONNX Runtime.

Three choices make the exported graph fast at batch 1 on a CPU, and each is verified by the
parity check rather than trusted:

- **Fused preprocessing.** When the camera's frame size is a whole multiple of the net's input
  size (640x360 -> 160x90), what `fusionnav.data.transforms.preprocess` does (for whole multiples
  the area resize is a block mean and the nearest resize a strided pick) is split between two
  integer steps in NumPy (`frame_step`: sums of every fh rows of color, every fh-th/fw-th depth
  pixel) and the start of the graph (block means, depth scaling), so that each raw pixel is
  touched once, by a vectorized integer add. The graph's inputs: `color_row_sums` (1, h, W * 3)
  uint16, `depth` (1, h, w) uint16 (the picked pixels), `depth_scale_m` (1,) float32. Other sizes
  get a graph on preprocessed tensors and `preprocess` runs in Python before it.
- **8-bit weights for the large fully connected layers** and **int8 convolutions where the net
  tolerates them** (`fusionnav.robot.quantize`): each convolution's error is measured alone on
  half of the parity frames and they are taken least harmful first while the error stays within
  three quarters of the tolerance; the result must then pass on all the parity frames, or fewer
  rewrites are kept.

A masked modality is fed as an all-zero frame, which preprocessing maps to the all-zero input
the nets were trained with, so one file serves fused, color-only and depth-only runs.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from fusionnav.data.transforms import InputConfig, check_modality, encode_depth, preprocess
from fusionnav.errors import UserError
from fusionnav.robot.quantize import (DISABLED_OPTIMIZERS, activation_maxima, choose_int8_convolutions, fold_batch_norm,
                                      int8_convolution_candidates, with_8bit_fully_connected, with_int8_convolutions)

METADATA_KEY = "fusionnav"
SELECTION_SHARE_OF_TOLERANCE = 0.75  # the int8 convolutions chosen must keep the error within this share


def frame_step(color: np.ndarray, depth: np.ndarray, factors: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The NumPy half of the preprocessing of a `RawFrameNet` graph: the sums of every `fh` rows of the
    uint8 color frame, (1, h, W * 3) uint16, and every fh-th row and fw-th column of depth, (1, h, w)
    uint16. Integer adds in NumPy take a fifth of the time of ONNX Runtime's float cast of every pixel."""
    fh, fw = factors
    rows = color.reshape(color.shape[0] // fh, fh, -1)
    sums = rows[:, 0].astype(np.uint16)
    for k in range(1, fh):
        sums += rows[:, k]
    return sums[None], np.ascontiguousarray(depth[::fh, ::fw], dtype=np.uint16)[None]


class RawFrameNet(nn.Module):
    """Raw sensor frames in (after `frame_step`), angular velocity out: `preprocess`'s steps as cheap
    graph operations, then the net.

    For frames `fh` x `fw` times the input size, `preprocess`'s area resize is the mean of each
    fh x fw block, and its nearest resize picks every fh-th row and fw-th column from the first.
    `frame_step` sums every fh rows and picks the depth pixels; the graph turns the row sums into block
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
        fh, fw = self.factors
        # (fw * 3, 3): sums each channel over fw pixels and scales the block sum to a [0, 1] mean
        block_mean = torch.eye(3).repeat(fw, 1) / (255.0 * fh * fw)
        self.register_buffer("block_mean", block_mean, persistent=False)

    def example_inputs(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        (h, w), fw = self.input_hw, self.factors[1]
        return (torch.zeros((1, h, w * fw * 3), dtype=torch.uint16), torch.zeros((1, h, w), dtype=torch.uint16),
                torch.tensor([0.001], dtype=torch.float32))

    def forward(self, color_row_sums: torch.Tensor, depth: torch.Tensor, depth_scale_m: torch.Tensor) -> torch.Tensor:
        (h, w), fw = self.input_hw, self.factors[1]
        color = (color_row_sums.float().reshape(h * w, fw * 3) @ self.block_mean)  # (h * w, 3) block means
        color = color.reshape(1, h, w, 3).permute(0, 3, 1, 2)
        depth = encode_depth(depth.float() * (depth_scale_m / self.max_depth_m), self.depth_encoding)[:, None]  # (1, 1, h, w)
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
        where = (f"raw {self.frame_hw[0]}x{self.frame_hw[1]} frames, preprocessing fused: NumPy row sums, then the graph"
                 if self.raw_frames
                 else "preprocessed tensors in, preprocessing in Python")
        weights = "8-bit fully connected weights" if self.quantized else "float32 weights"
        if self.int8_candidates:
            weights += f", {len(self.int8_convolutions)} of {self.int8_candidates} convolutions in int8"
        text = (f"wrote {self.path} ({where}; {weights}); parity on {self.frames_checked} dataset frames: "
                f"max abs error {self.max_abs_error_radps:.2e} rad/s vs torch")
        if self.quantized_max_abs_error_radps is not None and not self.quantized:
            text += f" (8-bit weights were tried: {self.quantized_max_abs_error_radps:.2e} rad/s, over the tolerance)"
        return text


def parity_frames(run_config: dict, data_dir: str | Path | None, count: int) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Up to `count` frames spread over the run's test episodes (or any episodes of `data_dir`)."""
    from fusionnav.data.episodes import list_episodes

    data = run_config.get("data", {})
    root = data_dir or data.get("root")
    if data_dir is None and not (root and Path(root).exists()):
        raise UserError("the parity check needs real frames and the run's dataset is not at hand; pass --data DATA")
    episodes = list_episodes(root)
    test_names = set(data.get("split", {}).get("test", [])) if data_dir is None else set()
    chosen = [e for e in episodes if e.name in test_names] or episodes
    index = [(e, i) for e in chosen for i in range(len(e))]
    picks = np.linspace(0, len(index) - 1, num=min(count, len(index))).round().astype(int)
    frames = [(np.array(index[p][0].color[index[p][1]]), np.array(index[p][0].depth[index[p][1]]),
               index[p][0].meta.depth_scale_m) for p in picks]
    shapes = {f[0].shape for f in frames}
    if len(shapes) > 1:
        raise UserError(f"the parity frames come in several sizes {sorted(shapes)}; pass --data with one camera's episodes")
    return frames


def export_onnx(run_dir: str | Path, out_path: str | Path | None = None, data_dir: str | Path | None = None,
                frames: int = 16, quantize: bool = True, tolerance_radps: float = 1e-3,
                preprocess_in_graph: bool = True) -> ExportReport:
    """Export RUN's net to ONNX (default RUN/model.onnx) and check it against torch on dataset frames.

    The file is written only if its outputs are within `tolerance_radps` of torch's on every frame.
    `preprocess_in_graph=False` always gives a graph on preprocessed tensors.
    """
    from fusionnav.policy import Policy

    reference = Policy.from_run(run_dir)
    checked = parity_frames(reference.run_config, data_dir, frames)
    frame_hw = checked[0][0].shape[:2]
    h, w = reference.input_config.input_hw
    raw_frames = preprocess_in_graph and frame_hw[0] % h == 0 and frame_hw[1] % w == 0
    out_path = Path(out_path) if out_path else Path(run_dir) / "model.onnx"
    tmp = out_path.with_name(out_path.name + ".tmp")
    graph = _export_graph(reference, frame_hw, raw_frames)
    metadata = {"model": reference.name, "modality": reference.modality, "input": reference.input_config.to_json(),
                "raw_frames": raw_frames, "frame_hw": list(frame_hw)}
    expected = np.array([reference(c, d, s) for c, d, s in checked])

    every_frame, selection = range(len(checked)), range(0, len(checked), 2)

    def error_of(model_proto, frames=every_frame, quantized: bool = False, convolutions=()) -> float:
        """Max |output - torch's| over the parity frames numbered `frames`."""
        _save(model_proto, {**metadata, "quantized": quantized, "int8_convolutions": len(convolutions)}, tmp)
        candidate = OnnxPolicy(tmp, modality=reference.modality)
        return float(max(abs(candidate(*checked[i]) - expected[i]) for i in frames))

    try:
        fp32_error = error_of(graph)
        if not fp32_error <= tolerance_radps:
            raise UserError(f"the ONNX export differs from torch by {fp32_error:.2e} rad/s "
                            f"(tolerance {tolerance_radps:g}); nothing was written")
        best, error, quantized, quantized_error, convolutions = graph, fp32_error, False, None, ()
        candidates = int8_convolution_candidates(graph) if quantize else {}
        smaller = with_8bit_fully_connected(graph) if quantize else None
        if smaller is not None:
            quantized_error = error_of(smaller, quantized=True)
            if quantized_error <= tolerance_radps:
                best, error, quantized = smaller, quantized_error, True
        if candidates:
            _save(graph, {**metadata, "quantized": False, "int8_convolutions": 0}, tmp)
            feeder = OnnxPolicy(tmp, modality=reference.modality)  # feeds in the graph's own input format
            maxima = activation_maxima(graph, sorted({t for pair in candidates.values() for t in pair}),
                                       [feeder.feeds(*checked[i]) for i in selection], _session)

            def rewritten(names):
                graph_int8 = with_int8_convolutions(graph, {n: candidates[n] for n in names}, maxima)
                return (with_8bit_fully_connected(graph_int8) if quantized else None) or graph_int8

            chosen, _ = choose_int8_convolutions(
                list(candidates), lambda names: error_of(rewritten(names), selection, quantized, names),
                SELECTION_SHARE_OF_TOLERANCE * tolerance_radps)
            while chosen:  # the choice was made on half the frames: it must hold on all of them
                candidate_error = error_of(rewritten(chosen), every_frame, quantized, chosen)
                if candidate_error <= tolerance_radps:
                    best, error, convolutions = rewritten(chosen), candidate_error, tuple(chosen)
                    break
                chosen = chosen[:-1]
        _save(best, {**metadata, "quantized": quantized, "int8_convolutions": len(convolutions)}, tmp)
        os.replace(tmp, out_path)
    finally:
        tmp.unlink(missing_ok=True)
    return ExportReport(out_path, len(checked), error, raw_frames, tuple(frame_hw), quantized, quantized_error,
                        convolutions, len(candidates))


def _session(model_proto):
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.log_severity_level = 3
    return ort.InferenceSession(model_proto.SerializeToString(), options, providers=["CPUExecutionProvider"],
                                disabled_optimizers=DISABLED_OPTIMIZERS)


def _export_graph(reference, frame_hw: tuple[int, int], raw_frames: bool):
    h, w = reference.input_config.input_hw
    if raw_frames:
        module = RawFrameNet(fold_batch_norm(reference.model), reference.input_config, frame_hw).eval()
        example = module.example_inputs()
        names = ["color_row_sums", "depth", "depth_scale_m"]
    else:
        module = fold_batch_norm(reference.model)
        example = (torch.zeros((1, 3, h, w)), torch.zeros((1, 1, h, w)))
        names = ["color", "depth"]
    with _quiet_exporter():
        program = torch.onnx.export(module, example, input_names=names, output_names=["angular_velocity"],
                                    dynamo=True, verbose=False)
    return program.model_proto


@contextlib.contextmanager
def _quiet_exporter():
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


def _save(model_proto, metadata: dict, path: Path) -> None:
    import onnx

    del model_proto.metadata_props[:]
    entry = model_proto.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps(metadata)
    onnx.save(model_proto, str(path))


class OnnxPolicy:
    """An exported policy on ONNX Runtime; called like `fusionnav.policy.Policy` on raw frames."""

    def __init__(self, path: str | Path, modality: str | None = None, threads: int = 2,
                 providers: list[str] | None = None):
        try:
            import onnxruntime as ort
        except ImportError:
            raise UserError("onnxruntime is not installed; pip install 'fusionnav[deploy]'") from None
        path = Path(path)
        if not path.is_file():
            raise UserError(f"ONNX policy {path} does not exist; export one with 'fusionnav export RUN --onnx'")
        missing = [p for p in providers or [] if p not in ort.get_available_providers()]
        if missing:  # ONNX Runtime would only warn and fall back to the CPU, which may miss every deadline
            raise UserError(f"ONNX Runtime provider {', '.join(missing)} is not available in this onnxruntime "
                            f"build (available: {', '.join(ort.get_available_providers())})")
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.log_severity_level = 3
        options.add_session_config_entry("session.force_spinning_stop", "1")
        try:
            self.session = ort.InferenceSession(str(path), options, providers=providers or ["CPUExecutionProvider"],
                                                disabled_optimizers=DISABLED_OPTIMIZERS)
        except Exception as err:  # onnxruntime raises its own exception types for unreadable models
            raise UserError(f"{path} is not a loadable ONNX model ({str(err).splitlines()[0]})") from None
        self.providers = self.session.get_providers()
        raw = self.session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
        if raw is None:
            raise UserError(f"{path} was not exported by fusionnav (no '{METADATA_KEY}' metadata); "
                            "export it with 'fusionnav export RUN --onnx'")
        self.metadata = json.loads(raw)
        self.path = path
        self.name = self.metadata["model"]
        self.input_config = InputConfig.from_json(self.metadata["input"])
        self.modality = check_modality(modality or self.metadata["modality"])
        self.raw_frames = bool(self.metadata["raw_frames"])
        self.frame_hw = tuple(self.metadata["frame_hw"])
        h, w = self.input_config.input_hw
        self.factors = (self.frame_hw[0] // h, self.frame_hw[1] // w)
        self._blank: dict[tuple, np.ndarray] = {}

    def _zeros_like(self, array: np.ndarray) -> np.ndarray:
        key = (array.shape, array.dtype.str)
        if key not in self._blank:
            self._blank[key] = np.zeros_like(array)
        return self._blank[key]

    def feeds(self, color: np.ndarray, depth: np.ndarray, depth_scale_m: float = 0.001) -> dict[str, np.ndarray]:
        """The graph's inputs for one pair of raw frames."""
        if not self.raw_frames:
            color_t, depth_t = preprocess(color, depth, depth_scale_m, self.input_config, self.modality)
            return {"color": color_t[None].numpy(), "depth": depth_t[None].numpy()}
        if color.shape != (*self.frame_hw, 3) or color.dtype != np.uint8 or depth.shape != self.frame_hw:
            raise UserError(f"{self.path} takes {self.frame_hw[0]}x{self.frame_hw[1]} frames (uint8 RGB color, uint16 "
                            f"depth); got color {color.shape} {color.dtype} and depth {depth.shape}; export again "
                            "with a dataset recorded at this camera size")
        if self.modality == "depth":
            color = self._zeros_like(color)
        elif self.modality == "color":
            depth = self._zeros_like(depth)
        color_row_sums, depth_picked = frame_step(color, depth, self.factors)
        return {"color_row_sums": color_row_sums, "depth": depth_picked, "depth_scale_m": np.array([depth_scale_m], np.float32)}

    def __call__(self, color: np.ndarray, depth: np.ndarray, depth_scale_m: float = 0.001) -> float:
        return float(self.session.run(None, self.feeds(color, depth, depth_scale_m))[0][0])
