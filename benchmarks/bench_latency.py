"""Per-frame latency of NetEmb at the paper's input size, batch 1, 2 threads: eager PyTorch, a plain
ONNX export, and the deployed path, each against this machine's roofline bound for the representation
it runs, measured in the same run.

    python benchmarks/bench_latency.py [--rounds 7] [--iters 20]

The machine's speed drifts (a shared host: the same call can take twice as long a minute later),
so every variant is timed in each of many short rounds, the variants taking turns within a round,
and each figure is a ratio formed *within* a round and then taken as the median over rounds.
Times printed are medians over rounds. It prints:

- eager PyTorch (the net on preprocessed tensors, and the torch policy on raw frames, which adds
  `preprocess`), plain ONNX Runtime (float32 graph on preprocessed tensors) and the deployed path
  (what `fusionnav export RUN --onnx` writes for 640x360 frames: fused preprocessing, 8-bit
  weights in the large fully connected layers, int8 convolutions where the parity allows) on raw
  frames;
- each graph's roofline bound, for the representation it runs: the larger of its arithmetic and
  its weights' bytes as stored (1 byte where int8/uint8, 4 where float32; `graph_cost` reads them
  node by node from the exported ONNX graph) over the memory bandwidth. The arithmetic is its int8
  multiply-adds (QLinearConv, MatMulNBits) at ONNX Runtime's int8 MatMulInteger peak plus its
  float32 ones at ONNX Runtime's float32 MatMul peak, both measured on the deployed policy's
  thread count; the bandwidth is the faster of a NumPy copy (bytes read + written) and an ONNX
  Runtime read stream, over 512 MiB. All of it is measured here in the same interleaved rounds.
  Eager PyTorch and the plain export are held to the float32 graph's bound, the deployed graphs to
  their own. A figure below 1.0x its bound means the bound counts work that the graph does not do
  (or a peak measured too low): the benchmark says so and fails;
- the loop's own overhead per frame: decoding two sensor_msgs/Image messages, preprocessing (the
  NumPy `frame_step` plus a graph holding only the deployed graph's preprocessing nodes, so an
  upper bound: that graph pays its own call), and building the command
  (clamp, Eq. 9, a geometry_msgs/Twist serialized when ROS is installed, else the serial line);
- the speed-up over eager PyTorch, like for like twice: the deployed policy against the torch
  policy, both from raw frames to a command, and the deployed graph on preprocessed tensors against
  the eager net on the same tensors; the 3x target applies to each;
- the deployed path's max |onnx - torch| on the dataset's frames, for a net whose fully connected
  layers were fitted to the dataset's labels (see `make_run`).
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

FRAME_HW = (360, 640)  # a D415 mode; 4x the net's 90x160 input in both directions
THREADS = 2  # torch's and every ONNX Runtime session's (the deployed policy's default)
FIT_LR = 1e-4  # learning rate of the fully connected layers' fit in `make_run`
TARGETS = {
    "bound_ratio": 1.5,
    "speedup_vs_eager": 3.0,
    "speedup_vs_eager_net": 3.0,
    "max_error_radps": 1e-3,
    "overhead_share": 0.15,
}


def timed(fn, iters: int) -> float:
    """Median seconds per call over `iters` calls."""
    samples = []
    for _ in range(iters):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return float(np.median(samples))


def timed_pair(fn, baseline, iters: int) -> tuple[float, float, float]:
    """Median seconds of `fn`, of `baseline` and of their difference, the two called alternately
    `iters` times each so that the difference is measured under the same conditions call by call."""
    samples = []
    for _ in range(iters):
        start = time.perf_counter()
        fn()
        middle = time.perf_counter()
        baseline()
        samples.append((middle - start, time.perf_counter() - middle))
    first, second = np.array(samples).T
    return float(np.median(first)), float(np.median(second)), float(np.median(first - second))


def interleaved(measures: dict, rounds: int) -> dict[str, np.ndarray]:
    """Per-round seconds of every figure that the `measures` (each a function timing one round and
    returning {figure: seconds}) give, shape (rounds,); the measures take turns within every round
    so that a burst of load elsewhere hits all of them alike."""
    for measure in measures.values():  # warm up: first calls allocate and pick kernels
        measure()
    times: dict[str, list[float]] = {}
    for _ in range(rounds):
        for measure in measures.values():
            for name, seconds in measure().items():
                times.setdefault(name, []).append(seconds)
    return {name: np.array(samples) for name, samples in times.items()}


PEAK_N = 1024  # matrix side of the peak measurements: 1 G multiply-adds, far beyond the caches' reuse limits
STREAM_BYTES = 512 * 2**20  # larger than the caches by far (8 MiB L3 here)


def matmul_graph(kind: str) -> bytes:
    """A serialized ONNX graph multiplying a PEAK_N-square input by a PEAK_N-square constant: a float32
    MatMul, or for `kind="int8"` a MatMulInteger of uint8 activations by int8 weights (the u8s8
    integer GEMM of ONNX Runtime's MLAS, the one its QLinearConv and integer matmuls run on)."""
    from onnx import TensorProto, helper, numpy_helper

    n = PEAK_N
    if kind == "int8":
        weight = numpy_helper.from_array(np.ones((n, n), np.int8), "weight")
        node = helper.make_node("MatMulInteger", ["x", "weight"], ["y"])
        types = TensorProto.UINT8, TensorProto.INT32
    else:
        weight = numpy_helper.from_array(np.ones((n, n), np.float32), "weight")
        node = helper.make_node("MatMul", ["x", "weight"], ["y"])
        types = TensorProto.FLOAT, TensorProto.FLOAT
    graph = helper.make_graph(
        [node],
        f"{kind}_peak",
        [helper.make_tensor_value_info("x", types[0], [n, n])],
        [helper.make_tensor_value_info("y", types[1], [n, n])],
        [weight],
    )
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]).SerializeToString()


def read_graph() -> bytes:
    """A serialized ONNX graph summing a STREAM_BYTES float32 input (a multi-threaded read stream)."""
    from onnx import TensorProto, helper

    length = STREAM_BYTES // 4
    node = helper.make_node("ReduceSum", ["x"], ["y"], keepdims=0)
    graph = helper.make_graph(
        [node],
        "read_stream",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [length])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [])],
    )
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]).SerializeToString()


def machine_variants(threads: int) -> tuple[dict, dict]:
    """Work done and timed calls for this machine's peaks, measured with ONNX Runtime on `threads`
    threads as the deployed policy runs: multiply-adds per second of its float32 MatMul and of its
    int8 integer matmul, and memory bandwidth (the faster of a NumPy copy, bytes read + written, and
    an ONNX Runtime read stream)."""
    from fusionnav.policy.onnx_policy import inference_session

    n = PEAK_N
    float_session = inference_session(matmul_graph("float32"), threads=threads)
    int8_session = inference_session(matmul_graph("int8"), threads=threads)
    read_session = inference_session(read_graph(), threads=threads)
    float_feed = {"x": np.ones((n, n), np.float32)}
    int8_feed = {"x": np.ones((n, n), np.uint8)}
    source = np.ones(STREAM_BYTES // 4, dtype=np.float32)
    target = np.empty_like(source)
    work = {"float32_macs": n**3, "int8_macs": n**3, "copy_bytes": 2 * source.nbytes, "read_bytes": source.nbytes}
    return work, {
        "float32_macs": lambda: {"float32_macs": timed(lambda: float_session.run(None, float_feed), 3)},
        "int8_macs": lambda: {"int8_macs": timed(lambda: int8_session.run(None, int8_feed), 3)},
        "copy_bytes": lambda: {"copy_bytes": timed(lambda: np.copyto(target, source), 2)},
        "read_bytes": lambda: {"read_bytes": timed(lambda: read_session.run(None, {"x": source}), 2)},
    }


def graph_cost(path: Path) -> dict[str, int]:
    """What an exported graph must do per call, node by node: multiply-adds of its convolutions and
    matrix products by the kernel that runs them (`int8_macs`: Conv on DequantizeLinear'd int8
    weights, which ONNX Runtime fuses into QLinearConv, and MatMulNBits, whose accuracy level 4
    takes int8 products; `float32_macs`: every other Conv, Gemm and MatMul), and the bytes of its
    weights as stored (`weight_bytes`, and per data type). Elementwise work and pooling are left
    out, so the cost is a lower bound."""
    import onnx
    from onnx import helper

    model_proto = onnx.shape_inference.infer_shapes(onnx.load(path))
    graph = model_proto.graph
    initializers = {i.name: i for i in graph.initializer}
    producers = {out: node for node in graph.node for out in node.output}
    shapes = {
        value.name: [d.dim_value or 1 for d in value.type.tensor_type.shape.dim]
        for value in [*graph.input, *graph.value_info, *graph.output]
    }

    def shape(name: str) -> list[int]:
        return list(initializers[name].dims) if name in initializers else shapes.get(name, [])

    def int8_weight(name: str) -> bool:
        maker = producers.get(name)
        return (
            maker is not None
            and maker.op_type == "DequantizeLinear"
            and maker.input[0] in initializers
            and initializers[maker.input[0]].data_type == onnx.TensorProto.INT8
        )

    cost = {"int8_macs": 0, "float32_macs": 0}
    for node in graph.node:
        attributes = {a.name: helper.get_attribute_value(a) for a in node.attribute}
        if node.op_type == "Conv":
            out_channels, in_per_group, *kernel = shape(node.input[1]) or shape(producers[node.input[1]].input[0])
            output = shape(node.output[0])
            if not output:
                raise RuntimeError(f"no shape for {node.name}'s output; the graph's shape inference failed there")
            kind = "int8_macs" if int8_weight(node.input[1]) else "float32_macs"
            cost[kind] += int(np.prod(output)) * in_per_group * int(np.prod(kernel))
        elif node.op_type == "MatMulNBits":
            rows = int(np.prod(shape(node.input[0])[:-1] or [1]))
            cost["int8_macs"] += rows * attributes["K"] * attributes["N"]
        elif node.op_type in ("Gemm", "MatMul"):
            a, b = shape(node.input[0]), shape(node.input[1])
            rows = int(np.prod(a[:-1] or [1])) if not attributes.get("transA") else a[-1]
            inner, columns = (b[::-1] if attributes.get("transB") else b)[-2:]
            cost["float32_macs"] += rows * inner * columns
    for initializer in graph.initializer:
        array = onnx.numpy_helper.to_array(initializer)
        key = f"{array.dtype}_weight_bytes"
        cost[key] = cost.get(key, 0) + array.nbytes
        cost["weight_bytes"] = cost.get("weight_bytes", 0) + array.nbytes
    return cost


def roofline_bound(cost: dict[str, int], peaks: dict[str, np.ndarray], bandwidth: np.ndarray) -> np.ndarray:
    """Per-round seconds below which a call of a graph of this `cost` cannot run: the larger of its
    arithmetic (int8 multiply-adds at the int8 peak plus float32 ones at the float32 peak, the two
    sharing the cores) and its weights' bytes over the memory bandwidth."""
    compute = cost["int8_macs"] / peaks["int8_macs"] + cost["float32_macs"] / peaks["float32_macs"]
    return np.maximum(compute, cost["weight_bytes"] / bandwidth)


def make_run(root: Path):
    """A NetEmb run at the reference sizes, and a dataset of 640x360 frames for the parity check.

    Training all of NetEmb would take this benchmark minutes, so the trunks keep their seeded
    random weights and only the fully connected layers (the ones that get 8-bit weights) are
    fitted to the dataset's labels: their activations and outputs then vary with the image as a
    trained net's do, and the parity error is measured where it matters.
    """
    from fusionnav.data.episodes import list_episodes
    from fusionnav.data.synthetic import write_synthetic_dataset
    from fusionnav.data.transforms import InputConfig, preprocess
    from fusionnav.models import build_model, make_config
    from fusionnav.train.checkpoint import save_weights
    from fusionnav.train.run_config import RunConfig

    data = write_synthetic_dataset(
        root / "data", episodes=2, frames_per_episode=16, height=FRAME_HW[0], width=FRAME_HW[1]
    )
    torch.manual_seed(0)
    config, input_config = make_config("netemb"), InputConfig()
    model = build_model(config).eval()
    episodes = list_episodes(data)
    frames = [(np.array(e.color[i]), np.array(e.depth[i])) for e in episodes for i in range(len(e))]
    labels = torch.tensor(np.concatenate([e.angular_velocity_radps for e in episodes]), dtype=torch.float32)
    inputs = [preprocess(c, d, 0.001, input_config) for c, d in frames]
    with torch.no_grad():
        color_features = model.color_trunk(torch.stack([i[0] for i in inputs]))
        depth_features = model.depth_trunk(torch.stack([i[1] for i in inputs]))
    fitted = [*model.color_embed.parameters(), *model.depth_embed.parameters(), *model.head.parameters()]
    optimizer = torch.optim.Adam(fitted, lr=FIT_LR)
    for _ in range(60):
        pick = torch.randint(0, len(labels), (16,))
        predicted = model.head(model.fuse(color_features[pick], depth_features[pick])).squeeze(-1)
        loss = torch.nn.functional.mse_loss(predicted, labels[pick])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    run = root / "run"
    run.mkdir()
    save_weights(model, run / "model.safetensors")
    RunConfig.from_json(
        {
            "status": "complete",
            "model": config.to_json(),
            "input": input_config.to_json(),
            "training": {"lr": FIT_LR},
            "data": {"root": str(data), "split": {"test": [e.name for e in episodes]}},
        }
    ).write(run)
    return run, frames


def preprocessing_only_session(reference, path: Path, frame_hw: tuple[int, int]):
    """An ONNX Runtime session (the deployed policy's options) on the deployed graph's preprocessing nodes alone."""
    from fusionnav.export.onnx_export import RawFrameNet, quiet_exporter, save_with_metadata
    from fusionnav.policy.onnx_policy import OnnxPolicy

    class Inputs(torch.nn.Module):
        def forward(self, color, depth):
            return color, depth

    module = RawFrameNet(Inputs(), reference.input_config, frame_hw).eval()
    with quiet_exporter():
        program = torch.onnx.export(
            module,
            module.example_inputs(),
            input_names=["color_row_sums", "depth", "depth_scale_m"],
            dynamo=True,
            verbose=False,
        )
    save_with_metadata(
        program.model_proto,
        {
            "model": "preprocessing",
            "modality": "fused",
            "input": reference.input_config.to_json(),
            "raw_frames": True,
            "frame_hw": list(frame_hw),
        },
        path,
    )
    return OnnxPolicy(path).session


def ros_twist_publisher():
    """A function that builds and serializes a geometry_msgs/Twist, or None without ROS."""
    try:
        from fusionnav.ros.env import import_ros

        twist_class = import_ros("geometry_msgs.msg").Twist
    except Exception:  # no ROS on this machine: the serial line stands in
        return None

    def publish(command):
        message = twist_class()
        message.linear.x = command.linear_velocity_mps
        message.angular.z = command.angular_velocity_radps
        message.serialize(io.BytesIO())

    return publish


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--iters", type=int, default=10)
    args = parser.parse_args(argv)
    torch.set_num_threads(THREADS)

    from fusionnav.data.transforms import preprocess
    from fusionnav.export.onnx_export import export_onnx
    from fusionnav.policy.onnx_policy import OnnxPolicy, frame_step
    from fusionnav.policy.torch_policy import TorchPolicy
    from fusionnav.robot.loop import ControlLoop
    from fusionnav.ros.images import color_image_fields, color_to_rgb, depth_image_fields, depth_to_millimetres

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        run, frames = make_run(root)
        reference = TorchPolicy.from_run(run)
        model = reference.model
        color_t, depth_t = (t[None] for t in preprocess(*frames[0], 0.001, reference.input_config))
        plain = export_onnx(run, root / "plain.onnx", quantize=False, preprocess_in_graph=False)
        deployed = export_onnx(run, root / "deployed.onnx")
        deployed_tensors = export_onnx(run, root / "deployed_tensors.onnx", preprocess_in_graph=False)
        if not deployed.quantized or not deployed.raw_frames or not deployed_tensors.quantized:
            print(f"note: the deployed export is not the expected one: {deployed.format()}", file=sys.stderr)
        plain_session = OnnxPolicy(plain.path).session
        deployed_policy = OnnxPolicy(deployed.path)
        tensor_session = OnnxPolicy(deployed_tensors.path).session
        tensor_feeds = {"color": color_t.numpy(), "depth": depth_t.numpy()}
        color, depth = frames[0]

        color_msg = SimpleNamespace(**color_image_fields(color, "rgb8"))
        depth_msg = SimpleNamespace(**depth_image_fields(depth, "16UC1"))
        loop = ControlLoop(None, None, None)
        publish = ros_twist_publisher()
        if publish is None:

            def publish(command):  # the serial driver's line, without the port
                return f"V 1 {command.left_wheel_radps:.4f} {command.right_wheel_radps:.4f}\n".encode("ascii")

            publish_what = "serial line"
        else:
            publish_what = "geometry_msgs/Twist"

        def eager():
            with torch.inference_mode():
                model(color_t, depth_t)

        work, machine = machine_variants(THREADS)
        costs = {
            "float32": graph_cost(plain.path),
            "deployed": graph_cost(deployed.path),
            "deployed_tensors": graph_cost(deployed_tensors.path),
        }
        n = args.iters
        preprocess_session = preprocessing_only_session(reference, root / "preprocess.onnx", color.shape[:2])
        raw_feeds = deployed_policy.feeds(color, depth, 0.001)

        def preprocessing():
            return {
                "frame_step": timed(
                    lambda: frame_step(
                        color, depth, deployed_policy.factors, deployed_policy.input_config.depth_resize
                    ),
                    n,
                ),
                "graph_preprocess": timed(lambda: preprocess_session.run(None, raw_feeds), n),
            }

        times = interleaved(
            {
                "eager": lambda: {"eager": timed(eager, n)},
                "eager_policy": lambda: {"eager_policy": timed(lambda: reference(color, depth, 0.001), n)},
                "onnx_plain": lambda: {"onnx_plain": timed(lambda: plain_session.run(None, tensor_feeds), n)},
                "deployed": lambda: {"deployed": timed(lambda: deployed_policy(color, depth, 0.001), n)},
                "deployed_model": lambda: {"deployed_model": timed(lambda: tensor_session.run(None, tensor_feeds), n)},
                "preprocess": preprocessing,
                "decode": lambda: {
                    "decode": timed(lambda: (color_to_rgb(color_msg), depth_to_millimetres(depth_msg)), n)
                },
                "publish": lambda: {"publish": timed(lambda: publish(loop.command_for(0.3)), n)},
                **machine,
            },
            args.rounds,
        )
        errors = [abs(deployed_policy(c, d, 0.001) - reference(c, d, 0.001)) for c, d in frames]

    work = {name: np.array(amount) for name, amount in work.items()}
    peaks = {kind: work[kind] / times.pop(kind) for kind in ("float32_macs", "int8_macs")}  # per round
    copy_bandwidth, read_bandwidth = (work[kind] / times.pop(kind) for kind in ("copy_bytes", "read_bytes"))
    bandwidth = np.maximum(copy_bandwidth, read_bandwidth)
    bounds = {graph: roofline_bound(cost, peaks, bandwidth) for graph, cost in costs.items()}
    bound_of = {  # the graph whose work each figure does at the least
        "eager": "float32",
        "eager_policy": "float32",
        "onnx_plain": "float32",
        "deployed": "deployed",
        "deployed_model": "deployed_tensors",
    }
    preprocess_s = times["frame_step"] + times["graph_preprocess"]
    overhead_s = times["decode"] + preprocess_s + times["publish"]

    def median(per_round) -> float:
        return float(np.median(per_round))

    ratio_to_bound = {name: median(times[name] / bounds[graph]) for name, graph in bound_of.items()}
    below_bound = {name: ratio for name, ratio in ratio_to_bound.items() if ratio < 1.0}
    figures = {
        "bound_ratio": ratio_to_bound["deployed"],
        "speedup_vs_eager": median(times["eager_policy"] / times["deployed"]),
        "speedup_vs_eager_net": median(times["eager"] / times["deployed_model"]),
        "max_error_radps": max(errors),
        "overhead_share": median(overhead_s / times["deployed_model"]),
    }
    ms = {k: median(v) * 1e3 for k, v in times.items()}
    bound_ms = {graph: median(bound) * 1e3 for graph, bound in bounds.items()}
    peaks = {kind: median(peak) for kind, peak in peaks.items()}
    copy_bandwidth, read_bandwidth, preprocess_s, overhead_s = map(
        median, (copy_bandwidth, read_bandwidth, preprocess_s, overhead_s)
    )
    spread = {k: float(np.percentile(v, 90) / np.percentile(v, 10)) for k, v in times.items()}
    passed = {
        "bound_holds": not below_bound,
        "bound_ratio": figures["bound_ratio"] <= TARGETS["bound_ratio"],
        "speedup_vs_eager": figures["speedup_vs_eager"] >= TARGETS["speedup_vs_eager"],
        "speedup_vs_eager_net": figures["speedup_vs_eager_net"] >= TARGETS["speedup_vs_eager_net"],
        "max_error_radps": figures["max_error_radps"] <= TARGETS["max_error_radps"],
        "overhead_share": figures["overhead_share"] <= TARGETS["overhead_share"],
    }
    mark = {True: "ok", False: "MISSED"}
    print(
        f"NetEmb, input 3x90x160 + 1x90x160, batch 1, {torch.get_num_threads()} threads; "
        f"frames {FRAME_HW[1]}x{FRAME_HW[0]}; {args.rounds} rounds x {args.iters} calls, medians over rounds "
        f"(eager's slowest/fastest round: {spread['eager']:.2f}x)"
    )
    print(
        f"machine (ONNX Runtime, {THREADS} threads): float32 MatMul {peaks['float32_macs'] / 1e9:.1f} GMAC/s, "
        f"int8 MatMulInteger {peaks['int8_macs'] / 1e9:.1f} GMAC/s; memory {copy_bandwidth / 1e9:.1f} GB/s "
        f"(NumPy copy, read + write), {read_bandwidth / 1e9:.1f} GB/s (ONNX Runtime read), the faster counts"
    )
    for graph, cost in costs.items():
        stored = ", ".join(
            f"{cost[key] / 1e6:.2f} MB {key.removesuffix('_weight_bytes')}"
            for key in sorted(cost)
            if key.endswith("_weight_bytes") and cost[key] >= 1e4
        )
        compute_s = cost["int8_macs"] / peaks["int8_macs"] + cost["float32_macs"] / peaks["float32_macs"]
        memory_s = cost["weight_bytes"] / median(bandwidth)
        print(
            f"graph {graph + ':':18s}{cost['int8_macs'] / 1e6:6.1f} M int8 + {cost['float32_macs'] / 1e6:6.1f} M float32 "
            f"multiply-adds ({compute_s * 1e3:.2f} ms), weights {cost['weight_bytes'] / 1e6:.1f} MB as stored "
            f"({stored}; {memory_s * 1e3:.2f} ms) -> bound {bound_ms[graph]:.2f} ms"
        )
    print(
        f"eager PyTorch, net       {ms['eager']:7.2f} ms   {ratio_to_bound['eager']:5.2f}x bound (preprocessed tensors)"
    )
    print(
        f"eager PyTorch, policy    {ms['eager_policy']:7.2f} ms   {ratio_to_bound['eager_policy']:5.2f}x bound "
        f"(raw frames: preprocess + net)"
    )
    print(f"ONNX Runtime, plain      {ms['onnx_plain']:7.2f} ms   {ratio_to_bound['onnx_plain']:5.2f}x bound")
    print(
        f"deployed, raw frames     {ms['deployed']:7.2f} ms   {figures['bound_ratio']:5.2f}x its bound "
        f"(target <= {TARGETS['bound_ratio']}: {mark[passed['bound_ratio']]}); "
        f"{figures['speedup_vs_eager']:.2f}x faster than the eager policy (target >= {TARGETS['speedup_vs_eager']:g}: "
        f"{mark[passed['speedup_vs_eager']]})"
    )
    print(
        f"deployed, model only     {ms['deployed_model']:7.2f} ms   {ratio_to_bound['deployed_model']:5.2f}x its bound "
        f"(same graph on ready tensors); "
        f"{figures['speedup_vs_eager_net']:.2f}x faster than the eager net (target >= "
        f"{TARGETS['speedup_vs_eager_net']:g}: {mark[passed['speedup_vs_eager_net']]})"
    )
    print(
        f"parity: max |deployed - torch| {figures['max_error_radps']:.2e} rad/s on {len(errors)} dataset frames "
        f"(target <= {TARGETS['max_error_radps']:g}: {mark[passed['max_error_radps']]})"
    )
    print(
        f"loop overhead per frame: decode {ms['decode']:.3f} ms + preprocess {preprocess_s * 1e3:.3f} ms "
        f"(NumPy {ms['frame_step']:.3f} + graph {ms['graph_preprocess']:.3f}) + "
        f"command/{publish_what} {ms['publish']:.3f} ms = {overhead_s * 1e3:.3f} ms, "
        f"{figures['overhead_share']:.1%} of model time (target <= {TARGETS['overhead_share']:.0%}: "
        f"{mark[passed['overhead_share']]})"
    )
    if below_bound:
        print(
            "BUG IN THE BOUND: "
            + ", ".join(f"{name} runs at {ratio:.2f}x its bound" for name, ratio in below_bound.items())
            + "; a bound that a measurement beats counts work that graph does not do, or a peak set too low"
        )
    print(json.dumps({"times_ms": ms, "bound_ms": bound_ms, **figures, "passed": passed, "rounds": args.rounds}))
    return 0 if all(passed.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
