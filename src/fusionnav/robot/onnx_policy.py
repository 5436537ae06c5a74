"""ONNX export of a trained run, checked against torch on real frames, and a policy on ONNX Runtime.

Two choices make the exported graph fast at batch 1 on a CPU, and both are verified by the
parity check rather than trusted:

- **Preprocessing inside the graph.** When the camera's frame size is a whole multiple of the
  net's input size (640x360 -> 160x90), the graph takes the raw frames (color (1, H, W, 3) uint8,
  depth (1, H, W) uint16, the depth scale) and does what `fusionnav.data.transforms.preprocess`
  does itself (for whole multiples the area resize is a block mean and the nearest resize a
  strided pick). Other sizes get a graph on preprocessed tensors and `preprocess` runs in
  Python before it.
- **8-bit weights for the large fully connected layers** (ONNX Runtime's MatMulNBits, one scale
  per 32 weights, int8 products). At batch 1 those layers only stream their weights, so a
  quarter of the bytes is most of their time. Kept only when every parity frame's output stays
  within the tolerance of torch's; otherwise the float32 graph is written.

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

from fusionnav.data.transforms import InputConfig, check_modality, preprocess
from fusionnav.errors import UserError

QUANTIZE_MIN_WEIGHTS = 1 << 20  # fully connected layers at least this large get 8-bit weights
QUANT_BLOCK = 32
METADATA_KEY = "fusionnav"


class RawFrameNet(nn.Module):
    """Raw sensor frames in, angular velocity out: `preprocess`'s steps as cheap graph operations, then the net.

    For frames `fh` x `fw` times the input size, `preprocess`'s area resize is the mean of each
    fh x fw block, and its nearest resize picks every fh-th row and fw-th column from the first.
    The block sums are one sum over fh rows (the only pass over every raw pixel) and then one
    small matrix product (fw pixels x 3 channels -> 3 sums) on a quarter of the data; depth
    pixels are picked before they are converted. `export_onnx` checks the result against `preprocess` itself.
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
        fh, fw = self.factors
        # (fw * 3, 3): sums each channel over fw pixels and scales the block sum to a [0, 1] mean
        block_mean = torch.eye(3).repeat(fw, 1) / (255.0 * fh * fw)
        self.register_buffer("block_mean", block_mean, persistent=False)

    def forward(self, color: torch.Tensor, depth: torch.Tensor, depth_scale_m: torch.Tensor) -> torch.Tensor:
        (h, w), (fh, fw) = self.input_hw, self.factors
        color = color.reshape(h, fh, w * fw * 3).float().sum(dim=1)  # (h, W * 3): sums of fh rows
        color = (color.reshape(h * w, fw * 3) @ self.block_mean).reshape(1, h, w, 3).permute(0, 3, 1, 2)
        depth = depth[:, ::fh, ::fw].float()  # (1, h, w)
        depth = (depth * (depth_scale_m / self.max_depth_m)).clamp(0.0, 1.0)[:, None]
        return self.model(color, depth)


@dataclass
class ExportReport:
    path: Path
    frames_checked: int
    max_abs_error_radps: float
    raw_frames: bool  # preprocessing is inside the graph
    frame_hw: tuple[int, int]
    quantized: bool  # the large fully connected layers have 8-bit weights
    quantized_max_abs_error_radps: float | None  # the 8-bit graph's error, when one was tried

    def format(self) -> str:
        where = (f"raw {self.frame_hw[0]}x{self.frame_hw[1]} frames in, preprocessing in the graph" if self.raw_frames
                 else "preprocessed tensors in, preprocessing in Python")
        weights = "8-bit fully connected weights" if self.quantized else "float32 weights"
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

    def error_of(model_proto, quantized: bool) -> float:
        _save(model_proto, {**metadata, "quantized": quantized}, tmp)
        candidate = OnnxPolicy(tmp, modality=reference.modality)
        return float(np.max(np.abs(np.array([candidate(c, d, s) for c, d, s in checked]) - expected)))

    try:
        fp32_error = error_of(graph, quantized=False)
        if not fp32_error <= tolerance_radps:
            raise UserError(f"the ONNX export differs from torch by {fp32_error:.2e} rad/s "
                            f"(tolerance {tolerance_radps:g}); nothing was written")
        error, quantized, quantized_error = fp32_error, False, None
        smaller = _with_8bit_fully_connected(graph) if quantize else None
        if smaller is not None:
            quantized_error = error_of(smaller, quantized=True)
            if quantized_error <= tolerance_radps:
                error, quantized = quantized_error, True
            else:
                _save(graph, {**metadata, "quantized": False}, tmp)
        os.replace(tmp, out_path)
    finally:
        tmp.unlink(missing_ok=True)
    return ExportReport(out_path, len(checked), error, raw_frames, tuple(frame_hw), quantized, quantized_error)


def _export_graph(reference, frame_hw: tuple[int, int], raw_frames: bool):
    h, w = reference.input_config.input_hw
    if raw_frames:
        module = RawFrameNet(reference.model, reference.input_config, frame_hw).eval()
        example = (torch.zeros((1, *frame_hw, 3), dtype=torch.uint8), torch.zeros((1, *frame_hw), dtype=torch.uint16),
                   torch.tensor([0.001], dtype=torch.float32))
        names = ["color", "depth", "depth_scale_m"]
    else:
        module = reference.model.eval()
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


def _with_8bit_fully_connected(original):
    """A copy whose large Gemm layers have 8-bit weights (MatMulNBits, symmetric, one scale per
    QUANT_BLOCK weights), or None when the net has no layer that large."""
    import onnx
    from onnx import helper, numpy_helper

    model_proto = onnx.ModelProto()
    model_proto.CopyFrom(original)
    graph = model_proto.graph
    initializers = {i.name: i for i in graph.initializer}
    nodes, changed = [], False
    for node in graph.node:
        attributes = {a.name: helper.get_attribute_value(a) for a in node.attribute}
        weight = initializers.get(node.input[1]) if node.op_type == "Gemm" and len(node.input) > 1 else None
        plain = attributes.get("alpha", 1.0) == 1.0 and attributes.get("beta", 1.0) == 1.0 and not attributes.get("transA", 0)
        if weight is None or not plain or np.prod(weight.dims) < QUANTIZE_MIN_WEIGHTS:
            nodes.append(node)
            continue
        kn = numpy_helper.to_array(weight)
        kn = kn.T if attributes.get("transB", 0) else kn  # (K, N)
        k, n = kn.shape
        padded = -k % QUANT_BLOCK
        blocks = np.pad(kn.T, ((0, 0), (0, padded))).reshape(n, -1, QUANT_BLOCK)  # (N, K/block, block)
        scales = np.abs(blocks).max(axis=-1) / 127.0
        safe = np.where(scales > 0, scales, 1.0)
        quantized = (np.clip(np.round(blocks / safe[..., None]), -127, 127) + 128).astype(np.uint8)
        base = node.name or node.output[0]
        graph.initializer.extend([numpy_helper.from_array(quantized, f"{base}_q8"),
                                  numpy_helper.from_array(scales.astype(np.float32).ravel(), f"{base}_q8_scales")])
        inputs = [node.input[0], f"{base}_q8", f"{base}_q8_scales"]
        product = f"{base}_product" if len(node.input) > 2 else node.output[0]
        nodes.append(helper.make_node("MatMulNBits", inputs, [product], name=f"{base}_q8", domain="com.microsoft",
                                      K=k, N=n, bits=8, block_size=QUANT_BLOCK, accuracy_level=4))
        if len(node.input) > 2:
            nodes.append(helper.make_node("Add", [product, node.input[2]], [node.output[0]], name=f"{base}_bias"))
        changed = True
    if not changed:
        return None
    del graph.node[:]
    graph.node.extend(nodes)
    used = {name for node in graph.node for name in node.input}
    kept = [i for i in graph.initializer if i.name in used]
    del graph.initializer[:]
    graph.initializer.extend(kept)
    if not any(o.domain == "com.microsoft" for o in model_proto.opset_import):
        model_proto.opset_import.append(helper.make_opsetid("com.microsoft", 1))
    return model_proto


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
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.log_severity_level = 3
        options.add_session_config_entry("session.force_spinning_stop", "1")
        try:
            self.session = ort.InferenceSession(str(path), options, providers=providers or ["CPUExecutionProvider"])
        except Exception as err:  # onnxruntime raises its own exception types for unreadable models
            raise UserError(f"{path} is not a loadable ONNX model ({str(err).splitlines()[0]})") from None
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
        self._scale = np.zeros(1, np.float32)
        self._blank: dict[tuple, np.ndarray] = {}

    @classmethod
    def from_file(cls, path: str | Path, modality: str | None = None) -> OnnxPolicy:
        return cls(path, modality=modality)

    def _zeros_like(self, array: np.ndarray) -> np.ndarray:
        key = (array.shape, array.dtype.str)
        if key not in self._blank:
            self._blank[key] = np.zeros_like(array)
        return self._blank[key]

    def __call__(self, color: np.ndarray, depth: np.ndarray, depth_scale_m: float = 0.001) -> float:
        if not self.raw_frames:
            color_t, depth_t = preprocess(color, depth, depth_scale_m, self.input_config, self.modality)
            feeds = {"color": color_t[None].numpy(), "depth": depth_t[None].numpy()}
            return float(self.session.run(None, feeds)[0][0])
        if color.shape != (*self.frame_hw, 3) or color.dtype != np.uint8 or depth.shape != self.frame_hw:
            raise UserError(f"{self.path} takes {self.frame_hw[0]}x{self.frame_hw[1]} frames (uint8 RGB color, uint16 "
                            f"depth); got color {color.shape} {color.dtype} and depth {depth.shape}; export again "
                            "with a dataset recorded at this camera size")
        depth = depth.astype(np.uint16, copy=False)
        if self.modality == "depth":
            color = self._zeros_like(color)
        elif self.modality == "color":
            depth = self._zeros_like(depth)
        self._scale[0] = depth_scale_m
        feeds = {"color": np.ascontiguousarray(color)[None], "depth": np.ascontiguousarray(depth)[None],
                 "depth_scale_m": self._scale}
        return float(self.session.run(None, feeds)[0][0])

