"""An exported policy on ONNX Runtime: NumPy around the graph, no torch.

`fusionnav.export` writes the file with its settings in the model's metadata (`METADATA_KEY`).
Two kinds of graph:

- **Raw frames** (when the camera's frame size is a whole multiple of the net's input size,
  640x360 -> 160x90): the preprocessing is split between two integer steps in NumPy
  (`frame_step`: sums of every fh rows of color, every fh-th/fw-th depth pixel) and the start of
  the graph (block means, depth scaling and encoding), so that each raw pixel is touched once, by
  a vectorized integer add. Inputs: `color_row_sums` (1, h, W * 3) uint16, `depth` (1, h, w)
  uint16 (the picked pixels, or each block's closest reading), `depth_scale_m` (1,) float32.
- **Preprocessed tensors** (other sizes): `fusionnav.data.inputs.preprocess_numpy` runs before
  the graph; inputs `color` (1, 3, h, w) and `depth` (1, 1, h, w) float32.

A masked modality is fed as an all-zero frame, which preprocessing maps to the all-zero input
the nets were trained with, so one file serves fused, color-only and depth-only runs.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fusionnav import checks
from fusionnav.data.inputs import InputConfig, preprocess_numpy
from fusionnav.errors import UserError
from fusionnav.modalities import check_modality

METADATA_KEY = "fusionnav"
# ONNX Runtime would move the QuantizeLinear in front of a MaxPool that follows a float convolution,
# and a uint8 MaxPool outside the int8 layout region runs ~20x slower than the float one it replaced
DISABLED_OPTIMIZERS = ["QDQPropagationTransformer"]
RAW_FRAME_INPUTS = ("color_row_sums", "depth", "depth_scale_m")
TENSOR_INPUTS = ("color", "depth")


def frame_step(
    color: np.ndarray, depth: np.ndarray, factors: tuple[int, int], depth_resize: str = "nearest"
) -> tuple[np.ndarray, np.ndarray]:
    """The NumPy half of the preprocessing of a raw-frame graph: the sums of every `fh` rows of the
    uint8 color frame, (1, h, W * 3) uint16, and every fh-th row and fw-th column of depth, or with
    `depth_resize` "closest" the closest reading of each fh x fw block, (1, h, w) uint16. Integer adds
    in NumPy take a fifth of the time of ONNX Runtime's float cast of every pixel."""
    fh, fw = factors
    rows = color.reshape(color.shape[0] // fh, fh, -1)
    sums = rows[:, 0].astype(np.uint16)
    for k in range(1, fh):
        sums += rows[:, k]
    if depth_resize == "closest":  # `closest_reading`'s wrap-round, on strided blocks (6x faster than a reshape)
        shifted = depth.astype(np.uint16) - np.uint16(1)
        picked = shifted[::fh, ::fw].copy()
        for dy in range(fh):
            for dx in range(fw):
                np.minimum(picked, shifted[dy::fh, dx::fw], out=picked)
        picked += np.uint16(1)
    else:
        picked = depth[::fh, ::fw]
    return sums[None], np.ascontiguousarray(picked, dtype=np.uint16)[None]


def import_onnxruntime():
    try:
        import onnxruntime
    except ImportError:
        raise UserError("onnxruntime is not installed; pip install 'fusionnav[runtime]'") from None
    return onnxruntime


def inference_session(model: str | Path | bytes, threads: int = 2, providers: list[str] | None = None):
    """An ONNX Runtime session with the deployed policy's options on a model file or serialized model:
    `threads` intra-op threads that stop spinning after each run (leaving the cores to the camera
    and ROS threads between frames), all graph optimizations but `DISABLED_OPTIMIZERS`."""
    ort = import_onnxruntime()
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.log_severity_level = 3
    options.add_session_config_entry("session.force_spinning_stop", "1")
    return ort.InferenceSession(
        model if isinstance(model, bytes) else str(model),
        options,
        providers=providers or ["CPUExecutionProvider"],
        disabled_optimizers=DISABLED_OPTIMIZERS,
    )


class OnnxPolicy:
    """An exported policy on ONNX Runtime; called like every `fusionnav.policy.Policy` on raw frames."""

    def __init__(
        self, path: str | Path, modality: str | None = None, threads: int = 2, providers: list[str] | None = None
    ):
        ort = import_onnxruntime()
        path = Path(path)
        if not path.is_file():
            raise UserError(f"ONNX policy {path} does not exist; export one with 'fusionnav export RUN'")
        missing = [p for p in providers or [] if p not in ort.get_available_providers()]
        if missing:  # ONNX Runtime would only warn and fall back to the CPU, which may miss every deadline
            raise UserError(
                f"ONNX Runtime provider {', '.join(missing)} is not available in this onnxruntime "
                f"build (available: {', '.join(ort.get_available_providers())})"
            )
        try:
            self.session = inference_session(path, threads, providers)
        except Exception as err:  # onnxruntime raises its own exception types for unreadable models
            raise UserError(f"{path} is not a loadable ONNX model ({str(err).splitlines()[0]})") from None
        self.providers = self.session.get_providers()
        raw = self.session.get_modelmeta().custom_metadata_map.get(METADATA_KEY)
        if raw is None:
            raise UserError(
                f"{path} was not exported by fusionnav (no '{METADATA_KEY}' metadata); "
                "export it with 'fusionnav export RUN'"
            )
        self.path, self.threads = path, threads
        try:
            self.metadata = json.loads(raw)
            self.name = str(self.metadata["model"])
            self.input_config = InputConfig.from_json(self.metadata["input"])
            self.raw_frames = bool(self.metadata["raw_frames"])
            self.frame_hw = checks.sizes(self.metadata["frame_hw"], "frame_hw", length=2)
        except (json.JSONDecodeError, KeyError, TypeError, ValueError, UserError) as err:
            reason = f"{err.args[0]!r} is missing" if isinstance(err, KeyError) else str(err)
            raise UserError(
                f"{path}'s '{METADATA_KEY}' metadata is corrupt ({reason}); export it again with 'fusionnav export'"
            ) from None
        self.modality = check_modality(modality or self.metadata.get("modality", "fused"))
        h, w = self.input_config.input_hw
        self.factors = (self.frame_hw[0] // h, self.frame_hw[1] // w)
        self._blank: dict[tuple, np.ndarray] = {}

    @property
    def backend(self) -> dict:
        """What runs the net, as trials.json records it: the file and how much of its graph is quantized."""
        int8_convolutions = int(self.metadata.get("int8_convolutions", 0))
        quantized = bool(self.metadata.get("quantized", False))
        return {
            "name": "onnx",
            "file": str(self.path),
            "graph": "quantized" if quantized or int8_convolutions else "float32",
            "fully_connected_8bit": quantized,
            "int8_convolutions": int8_convolutions,
            "raw_frames": self.raw_frames,
            "providers": list(self.providers),
            "threads": self.threads,
        }

    def _zeros_like(self, array: np.ndarray) -> np.ndarray:
        key = (array.shape, array.dtype.str)
        if key not in self._blank:
            self._blank[key] = np.zeros_like(array)
        return self._blank[key]

    def feeds(self, color: np.ndarray, depth: np.ndarray, depth_scale_m: float = 0.001) -> dict[str, np.ndarray]:
        """The graph's inputs for one pair of raw frames."""
        if self.modality == "depth":
            color = self._zeros_like(color)
        elif self.modality == "color":
            depth = self._zeros_like(depth)
        if not self.raw_frames:
            color_in, depth_in = preprocess_numpy(color, depth, depth_scale_m, self.input_config)
            return dict(zip(TENSOR_INPUTS, (color_in[None], depth_in[None])))
        if color.shape != (*self.frame_hw, 3) or color.dtype != np.uint8 or depth.shape != self.frame_hw:
            raise UserError(
                f"{self.path} takes {self.frame_hw[0]}x{self.frame_hw[1]} frames (uint8 RGB color, uint16 "
                f"depth); got color {color.shape} {color.dtype} and depth {depth.shape}; export again "
                "with a dataset recorded at this camera size"
            )
        color_row_sums, depth_picked = frame_step(color, depth, self.factors, self.input_config.depth_resize)
        return dict(zip(RAW_FRAME_INPUTS, (color_row_sums, depth_picked, np.array([depth_scale_m], np.float32))))

    def __call__(self, color: np.ndarray, depth: np.ndarray, depth_scale_m: float = 0.001) -> float:
        return float(self.session.run(None, self.feeds(color, depth, depth_scale_m))[0][0])
