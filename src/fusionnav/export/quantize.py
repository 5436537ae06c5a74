"""Graph rewrites that make an exported net faster on a CPU at batch 1, each checked by the export's
parity test rather than trusted:

- **8-bit fully connected weights** (ONNX Runtime's MatMulNBits, symmetric, one scale per
  `QUANT_BLOCK` weights, int8 products). At batch 1 the large layers only stream their weights, so
  a quarter of the bytes is most of their time.
- **int8 convolutions** (QuantizeLinear/DequantizeLinear pairs that ONNX Runtime fuses into
  QLinearConv): weights per output channel, activations per tensor with ranges measured on real
  frames. Convolutions are compute bound, and int8 products run 2-3x faster than float32 here, but
  each one adds rounding to the output, and how much depends on the trained net. So
  `choose_int8_convolutions` measures every candidate's error alone and takes them, least
  harmful first, while the whole graph stays within an error budget.

Both work on the float32 graph that `torch.onnx.export` writes for a net whose BatchNorm layers
were folded into the convolutions (`fold_batch_norm`).
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

QUANTIZE_MIN_WEIGHTS = 1 << 20  # fully connected layers at least this large get 8-bit weights
QUANT_BLOCK = 32
INT8_MIN_INPUT_CHANNELS = 16  # thinner convolutions (the first, on 1-3 channels) run slower in int8 here


def fold_batch_norm(model: nn.Module) -> nn.Module:
    """A copy of `model` (in eval mode) with every Conv2d -> BatchNorm2d pair in a Sequential folded into one Conv2d."""
    folded = copy.deepcopy(model).eval()
    for module in folded.modules():
        if not isinstance(module, nn.Sequential):
            continue
        layers = list(module)
        for i in range(len(layers) - 1):
            if isinstance(layers[i], nn.Conv2d) and isinstance(layers[i + 1], nn.BatchNorm2d):
                module[i] = torch.nn.utils.fusion.fuse_conv_bn_eval(layers[i], layers[i + 1])
                module[i + 1] = nn.Identity()
    return folded


def with_8bit_fully_connected(original):
    """A copy whose large Gemm layers have 8-bit weights (MatMulNBits), or None when the net has no layer that large."""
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
        plain = (
            attributes.get("alpha", 1.0) == 1.0
            and attributes.get("beta", 1.0) == 1.0
            and not attributes.get("transA", 0)
        )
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
        graph.initializer.extend(
            [
                numpy_helper.from_array(quantized, f"{base}_q8"),
                numpy_helper.from_array(scales.astype(np.float32).ravel(), f"{base}_q8_scales"),
            ]
        )
        inputs = [node.input[0], f"{base}_q8", f"{base}_q8_scales"]
        product = f"{base}_product" if len(node.input) > 2 else node.output[0]
        nodes.append(
            helper.make_node(
                "MatMulNBits",
                inputs,
                [product],
                name=f"{base}_q8",
                domain="com.microsoft",
                K=k,
                N=n,
                bits=8,
                block_size=QUANT_BLOCK,
                accuracy_level=4,
            )
        )
        if len(node.input) > 2:
            nodes.append(helper.make_node("Add", [product, node.input[2]], [node.output[0]], name=f"{base}_bias"))
        changed = True
    if not changed:
        return None
    _replace_nodes(model_proto, nodes)
    if not any(o.domain == "com.microsoft" for o in model_proto.opset_import):
        model_proto.opset_import.append(helper.make_opsetid("com.microsoft", 1))
    return model_proto


def int8_convolution_candidates(model_proto) -> dict[str, tuple[str, str]]:
    """{conv node name: (the tensor its input scale comes from, its ReLU's output)} for every Conv with at
    least INT8_MIN_INPUT_CHANNELS input channels whose only consumer is a ReLU, in graph order. The
    scale of an input that a MaxPool made comes from the pool's input."""
    graph = model_proto.graph
    initializers = {i.name: i for i in graph.initializer}
    producers = {out: node for node in graph.node for out in node.output}
    consumers: dict[str, list] = {}
    for node in graph.node:
        for name in node.input:
            consumers.setdefault(name, []).append(node)
    found = {}
    for node in graph.node:
        if node.op_type != "Conv" or node.input[1] not in initializers:
            continue
        after = consumers.get(node.output[0], [])
        if (
            initializers[node.input[1]].dims[1] >= INT8_MIN_INPUT_CHANNELS
            and len(after) == 1
            and after[0].op_type == "Relu"
        ):
            pool = producers.get(node.input[0])
            pooled = pool is not None and pool.op_type == "MaxPool" and len(consumers[pool.input[0]]) == 1
            found[node.name] = (pool.input[0] if pooled else node.input[0], after[0].output[0])
    return found


def activation_maxima(model_proto, tensors: list[str], feeds: list[dict], session_factory) -> dict[str, float]:
    """The largest value each named intermediate tensor takes over `feeds` (one run per feed)."""
    import onnx
    from onnx import helper

    probe = onnx.ModelProto()
    probe.CopyFrom(model_proto)
    known = {o.name for o in probe.graph.output}
    probe.graph.output.extend(
        [helper.make_tensor_value_info(t, onnx.TensorProto.FLOAT, None) for t in tensors if t not in known]
    )
    session = session_factory(probe)
    maxima = dict.fromkeys(tensors, 0.0)
    for feed in feeds:
        for name, value in zip(tensors, session.run(tensors, feed)):
            maxima[name] = max(maxima[name], float(np.max(value)))
    return maxima


def with_int8_convolutions(original, convolutions: dict[str, tuple[str, str]], maxima: dict[str, float]):
    """A copy in which each named Conv (-> ReLU) runs in int8, in the pattern ONNX Runtime fuses into
    QLinearConv: uint8 QuantizeLinear -> DequantizeLinear pairs on its input and on its ReLU's output,
    scaled to the measured maxima of these non-negative tensors; int8 weights per output channel;
    int32 bias. An input made by a MaxPool takes the scale of the pool's input, so that between two
    int8 convolutions the pool sees one scale and runs on uint8. Load it with
    `fusionnav.policy.onnx_policy.DISABLED_OPTIMIZERS` (as every ONNX policy is)."""
    import onnx
    from onnx import helper, numpy_helper

    model_proto = onnx.ModelProto()
    model_proto.CopyFrom(original)
    graph = model_proto.graph
    initializers = {i.name: i for i in graph.initializer}
    scale_of = {name: np.float32(max(value, 1e-8) / 255.0) for name, value in maxima.items()}
    requantized = {relu_out: f"{conv}_out" for conv, (_, relu_out) in convolutions.items()}  # Q -> DQ after its maker
    added = []

    def constant(array, name):
        added.append(numpy_helper.from_array(array, name))
        return name

    def pair(tensor: str, output: str, scale_name: str, tag: str) -> list:
        scale = constant(np.array(scale_of[scale_name], np.float32), f"{tag}_scale")
        zero = constant(np.array(0, np.uint8), f"{tag}_zero")
        return [
            helper.make_node("QuantizeLinear", [tensor, scale, zero], [f"{tag}_q"], name=f"{tag}_q"),
            helper.make_node("DequantizeLinear", [f"{tag}_q", scale, zero], [output], name=f"{tag}_dq"),
        ]

    nodes = []
    for node in graph.node:
        if node.name in convolutions:
            tag, (source, _) = node.name, convolutions[node.name]
            nodes.extend(pair(node.input[0], f"{tag}_in_dq", source, f"{tag}_in"))
            weight = numpy_helper.to_array(initializers[node.input[1]])  # (out, in, kh, kw)
            w_scale = np.abs(weight).reshape(len(weight), -1).max(axis=1) / 127.0
            w_scale = np.where(w_scale > 0, w_scale, 1.0).astype(np.float32)
            w_int8 = np.clip(np.round(weight / w_scale[:, None, None, None]), -127, 127).astype(np.int8)
            w_names = [
                constant(w_int8, f"{tag}_w_int8"),
                constant(w_scale, f"{tag}_w_scale"),
                constant(np.zeros(len(weight), np.int8), f"{tag}_w_zero"),
            ]
            nodes.append(helper.make_node("DequantizeLinear", w_names, [f"{tag}_w"], name=f"{tag}_w_dq", axis=0))
            inputs = [f"{tag}_in_dq", f"{tag}_w"]
            if len(node.input) > 2 and node.input[2]:
                bias = numpy_helper.to_array(initializers[node.input[2]])
                b_scale = (w_scale * scale_of[source]).astype(np.float32)
                b_names = [
                    constant(np.round(bias / b_scale).astype(np.int32), f"{tag}_b_int32"),
                    constant(b_scale, f"{tag}_b_scale"),
                    constant(np.zeros(len(bias), np.int32), f"{tag}_b_zero"),
                ]
                nodes.append(helper.make_node("DequantizeLinear", b_names, [f"{tag}_b"], name=f"{tag}_b_dq", axis=0))
                inputs.append(f"{tag}_b")
            conv = onnx.NodeProto()
            conv.CopyFrom(node)
            del conv.input[:]
            conv.input.extend(inputs)
            node = conv
        if node.output and node.output[0] in requantized:
            tensor, tag = node.output[0], requantized[node.output[0]]
            renamed = onnx.NodeProto()
            renamed.CopyFrom(node)
            renamed.output[0] = f"{tensor}_float"
            nodes.append(renamed)
            nodes.extend(pair(f"{tensor}_float", tensor, tensor, tag))
        else:
            nodes.append(node)
    graph.initializer.extend(added)
    _replace_nodes(model_proto, nodes)
    return model_proto


def choose_int8_convolutions(
    candidates: list[str], error_with: Callable[[list[str]], float], budget_radps: float
) -> tuple[list[str], dict[str, float]]:
    """Greedy: each candidate's error alone, then candidates added least harmful first while the error of
    all chosen together stays within `budget_radps`. Returns (chosen, error alone of each candidate)."""
    alone = {name: error_with([name]) for name in candidates}
    chosen: list[str] = []
    for name in sorted(candidates, key=alone.get):
        if alone[name] > budget_radps:
            break
        if error_with([*chosen, name]) <= budget_radps:
            chosen.append(name)
    return chosen, alone


def _replace_nodes(model_proto, nodes: list) -> None:
    """Set the graph's nodes and drop the initializers nothing uses any more."""
    graph = model_proto.graph
    del graph.node[:]
    graph.node.extend(nodes)
    used = {name for node in graph.node for name in node.input}
    kept = [i for i in graph.initializer if i.name in used]
    del graph.initializer[:]
    graph.initializer.extend(kept)
