"""Per-frame latency of NetEmb at the paper's input size, batch 1, 2 threads: eager PyTorch, a plain
ONNX export, and the deployed path, against this machine's roofline bound measured in the same run.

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
- the roofline bound: max(FLOPs / matrix-multiply peak, weight bytes / copy bandwidth), with the
  peak (float32 2048^3 matmul) and the bandwidth (bytes read + written per second copying 512 MiB)
  measured here, in the same interleaved rounds;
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
TARGETS = {
    "bound_ratio": 1.3,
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


def machine_variants() -> tuple[dict, dict]:
    """Work done and timed calls for the matrix-multiply peak (float32 2048^3) and the copy bandwidth
    (an array larger than the caches; bytes read + written)."""
    n = 2048
    a, b = torch.rand(n, n), torch.rand(n, n)
    source = np.ones(512 * 2**20 // 4, dtype=np.float32)
    target = np.empty_like(source)
    work = {"matmul_flop": 2 * n**3, "copy_bytes": 2 * source.nbytes}
    return work, {
        "matmul_flop": lambda: {"matmul_flop": timed(lambda: torch.mm(a, b), 3)},
        "copy_bytes": lambda: {"copy_bytes": timed(lambda: np.copyto(target, source), 2)},
    }


def model_flops(model, color, depth) -> int:
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter, torch.inference_mode():
        model(color, depth)
    return int(counter.get_total_flops())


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
    optimizer = torch.optim.Adam(fitted, lr=1e-4)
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
    torch.set_num_threads(2)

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

        work, machine = machine_variants()
        n = args.iters
        preprocess_session = preprocessing_only_session(reference, root / "preprocess.onnx", color.shape[:2])
        raw_feeds = deployed_policy.feeds(color, depth, 0.001)

        def preprocessing():
            return {
                "frame_step": timed(lambda: frame_step(color, depth, deployed_policy.factors), n),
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

    flops = model_flops(model, color_t, depth_t)
    weight_bytes = sum(p.numel() * p.element_size() for p in model.parameters())
    peak = work["matmul_flop"] / times.pop("matmul_flop")  # per round
    bandwidth = work["copy_bytes"] / times.pop("copy_bytes")
    bound = np.maximum(flops / peak, weight_bytes / bandwidth)
    preprocess_s = times["frame_step"] + times["graph_preprocess"]
    overhead_s = times["decode"] + preprocess_s + times["publish"]

    def median(per_round) -> float:
        return float(np.median(per_round))

    figures = {
        "bound_ratio": median(times["deployed"] / bound),
        "speedup_vs_eager": median(times["eager_policy"] / times["deployed"]),
        "speedup_vs_eager_net": median(times["eager"] / times["deployed_model"]),
        "max_error_radps": max(errors),
        "overhead_share": median(overhead_s / times["deployed_model"]),
    }
    ms = {k: median(v) * 1e3 for k, v in times.items()}
    ratio_to_bound = {k: median(v / bound) for k, v in times.items()}
    peak, bandwidth, bound, preprocess_s, overhead_s = map(median, (peak, bandwidth, bound, preprocess_s, overhead_s))
    spread = {k: float(np.percentile(v, 90) / np.percentile(v, 10)) for k, v in times.items()}
    passed = {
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
    print(f"machine: matmul peak {peak / 1e9:.0f} GFLOP/s, copy bandwidth {bandwidth / 1e9:.1f} GB/s (read + write)")
    print(
        f"net: {flops / 1e9:.3f} GFLOP, {weight_bytes / 1e6:.1f} MB float32 weights -> roofline bound "
        f"{bound * 1e3:.2f} ms ({'compute' if flops / peak >= weight_bytes / bandwidth else 'memory'} bound)"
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
        f"deployed, raw frames     {ms['deployed']:7.2f} ms   {figures['bound_ratio']:5.2f}x bound "
        f"(target <= {TARGETS['bound_ratio']}: {mark[passed['bound_ratio']]}); "
        f"{figures['speedup_vs_eager']:.2f}x faster than the eager policy (target >= {TARGETS['speedup_vs_eager']:g}: "
        f"{mark[passed['speedup_vs_eager']]})"
    )
    print(
        f"deployed, model only     {ms['deployed_model']:7.2f} ms   (same graph on ready tensors); "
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
    print(json.dumps({"times_ms": ms, "bound_ms": bound * 1e3, **figures, "passed": passed, "rounds": args.rounds}))
    return 0 if all(passed.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
