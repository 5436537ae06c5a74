"""`fusionnav export RUN` and the ONNX Runtime policy: parity with torch on dataset frames."""

import numpy as np
import onnx
import pytest
import torch

from fusionnav.cli import main
from fusionnav.data.episodes import list_episodes
from fusionnav.data.inputs import DEPTH_ENCODINGS
from fusionnav.data.synthetic import write_synthetic_dataset
from fusionnav.data.transforms import InputConfig, preprocess
from fusionnav.errors import UserError
from fusionnav.export.onnx_export import RawFrameNet, export_onnx, quiet_exporter
from fusionnav.policy import Policy, load_policy
from fusionnav.policy.onnx_policy import RAW_FRAME_INPUTS, OnnxPolicy, frame_step, inference_session
from fusionnav.policy.torch_policy import TorchPolicy
from fusionnav.train.trainer import train_model


@pytest.fixture(scope="module")
def onnx_data(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("onnx") / "data", episodes=3, frames_per_episode=8)


def trained(tiny_config, onnx_data, tmp_path_factory, **overrides):
    config = tiny_config(onnx_data, tmp_path_factory.mktemp("onnx") / "run", max_epochs=1, **overrides)
    return train_model(config)


@pytest.fixture(scope="module")
def run_at_frame_size(tiny_config, onnx_data, tmp_path_factory):
    return trained(tiny_config, onnx_data, tmp_path_factory)  # input 45x80 = the frames' size


@pytest.fixture(scope="module")
def run_downscaling(tiny_config, onnx_data, tmp_path_factory):  # 45x80 frames -> 15x20 input: factors 3 and 4
    return trained(
        tiny_config,
        onnx_data,
        tmp_path_factory,
        model="netgated",
        input_hw=(15, 20),
        model_overrides={"trunk_channels": [8, 16], "embed_dim": 32, "head_dims": [16]},
    )


@pytest.fixture(scope="module")
def exported(run_at_frame_size):  # float32 throughout: the graph must equal torch's preprocessing and net
    assert main(["export", str(run_at_frame_size), "--no-quantize"]) == 0
    return run_at_frame_size / "model.onnx"


@pytest.fixture(scope="module")
def exported_downscaling(run_downscaling, tmp_path_factory):
    return export_onnx(run_downscaling, tmp_path_factory.mktemp("onnx") / "gated.onnx", quantize=False)


def frames_of(data):
    return [
        (np.array(e.color[i]), np.array(e.depth[i]), e.meta.depth_scale_m)
        for e in list_episodes(data)
        for i in range(len(e))
    ]


def max_error(run, onnx_path, data, modality=None):
    torch_policy, onnx_policy = TorchPolicy.from_run(run, modality), OnnxPolicy(onnx_path, modality=modality)
    return max(abs(torch_policy(*f) - onnx_policy(*f)) for f in frames_of(data))


def graph_of(path):
    return onnx.load(str(path)).graph


@pytest.mark.parametrize("resize", ["nearest", "closest"])
@pytest.mark.parametrize("encoding", DEPTH_ENCODINGS)
@pytest.mark.parametrize("frame_hw, input_hw", [((45, 80), (45, 80)), ((45, 80), (15, 20)), ((360, 640), (90, 160))])
def test_in_graph_preprocessing_equals_the_shared_preprocess(frame_hw, input_hw, encoding, resize, input_config):
    rng = np.random.default_rng(0)
    color = rng.integers(0, 256, (*frame_hw, 3), dtype=np.uint8)
    depth = rng.integers(0, 9000, frame_hw, dtype=np.uint16)
    depth[::7] = 0  # no readings
    config = input_config(input_hw, encoding, resize, frame_hw[0])
    net = RawFrameNet(lambda c, d: (c, d), config, frame_hw)
    row_sums, picked = frame_step(color, depth, net.factors, resize)
    color_t, depth_t = net(torch.from_numpy(row_sums), torch.from_numpy(picked), torch.tensor([0.001]))
    expected_color, expected_depth = preprocess(color, depth, 0.001, config)
    assert torch.allclose(color_t[0], expected_color, atol=1e-6) and torch.allclose(
        depth_t[0], expected_depth, atol=1e-6
    )


class _DepthInput(torch.nn.Module):
    """A stand-in net whose output is the depth input it is given."""

    def forward(self, color, depth):
        return depth


@pytest.mark.parametrize("encoding", DEPTH_ENCODINGS)
def test_the_exported_graph_encodes_depth_as_the_shared_preprocess(encoding, input_config):
    frame_hw, config = (45, 80), input_config((15, 20), encoding, frame_h=45)
    rng = np.random.default_rng(2)
    color = rng.integers(0, 256, (*frame_hw, 3), dtype=np.uint8)
    depth = rng.integers(0, 9000, frame_hw, dtype=np.uint16)
    depth[::5] = 0  # no readings
    net = RawFrameNet(_DepthInput(), config, frame_hw).eval()
    with quiet_exporter():
        program = torch.onnx.export(net, net.example_inputs(), input_names=list(RAW_FRAME_INPUTS), dynamo=True)
    session = inference_session(program.model_proto.SerializeToString())
    row_sums, picked = frame_step(color, depth, net.factors, config.depth_resize)
    (encoded,) = session.run(None, dict(zip(RAW_FRAME_INPUTS, (row_sums, picked, np.array([0.001], np.float32)))))
    np.testing.assert_allclose(encoded[0], preprocess(color, depth, 0.001, config)[1].numpy(), atol=1e-6)


def test_export_writes_an_onnx_file_matching_torch_on_dataset_frames(run_at_frame_size, exported, onnx_data):
    assert max_error(run_at_frame_size, exported, onnx_data) < 1e-5
    assert [(i.name, i.type.tensor_type.elem_type) for i in graph_of(exported).input] == [
        ("color_row_sums", onnx.TensorProto.UINT16),
        ("depth", onnx.TensorProto.UINT16),
        ("depth_scale_m", onnx.TensorProto.FLOAT),
    ]


def test_export_reports_the_parity_it_measured(run_downscaling, tmp_path, capsys):
    # --onnx, the old spelling, still works
    assert main(["export", str(run_downscaling), "--onnx", "--out", str(tmp_path / "m.onnx"), "--frames", "5"]) == 0
    out = capsys.readouterr().out
    assert "parity on 5 dataset frames: max abs error" in out and "preprocessing fused" in out


def test_export_puts_downscaling_into_the_graph_when_the_frame_size_is_a_multiple(
    run_downscaling, exported_downscaling, onnx_data
):
    report = exported_downscaling
    assert report.raw_frames and report.frame_hw == (45, 80)
    color_input = graph_of(report.path).input[0].type.tensor_type
    assert [d.dim_value for d in color_input.shape.dim] == [1, 15, 80 * 3]  # sums of 3 rows; the net takes 15x20
    assert max_error(run_downscaling, report.path, onnx_data) < 1e-5


def test_export_preprocesses_in_python_when_the_frame_size_is_not_a_multiple(
    tiny_config, onnx_data, tmp_path_factory, tmp_path
):
    run = trained(
        tiny_config,
        onnx_data,
        tmp_path_factory,
        input_hw=(20, 32),
        model_overrides={"trunk_channels": [8, 16], "embed_dim": 32, "head_dims": [16]},
    )
    report = export_onnx(run, tmp_path / "m.onnx", quantize=False)
    assert not report.raw_frames
    assert max_error(run, report.path, onnx_data) < 1e-5


def test_large_fully_connected_layers_get_8bit_weights_within_the_tolerance(
    tiny_config, onnx_data, tmp_path_factory, tmp_path
):
    run = trained(
        tiny_config,
        onnx_data,
        tmp_path_factory,
        model_overrides={"trunk_channels": [8, 16, 16, 16], "embed_dim": 8192, "head_dims": [16]},
    )
    report = export_onnx(run, tmp_path / "q.onnx")
    assert report.quantized and report.max_abs_error_radps <= 1e-3 and report.int8_candidates == 4
    assert sum(n.op_type == "MatMulNBits" for n in graph_of(report.path).node) == 2  # the two embeddings
    assert max_error(run, report.path, onnx_data) <= 1e-3
    strict = export_onnx(run, tmp_path / "strict.onnx", tolerance_radps=1e-6)
    assert not strict.quantized and strict.quantized_max_abs_error_radps > 1e-6 and not strict.int8_convolutions
    assert {"MatMulNBits", "QuantizeLinear"}.isdisjoint({n.op_type for n in graph_of(strict.path).node})


def test_int8_convolutions_are_kept_within_the_tolerance_and_run_as_qlinearconv(run_at_frame_size, onnx_data, tmp_path):
    import onnxruntime as ort

    report = export_onnx(run_at_frame_size, tmp_path / "int8.onnx")
    assert report.int8_candidates == 4  # the convolutions on >= 16 channels: two per trunk
    assert report.int8_convolutions and report.max_abs_error_radps <= 1e-3
    assert max_error(run_at_frame_size, report.path, onnx_data) <= 1e-3
    assert f"{len(report.int8_convolutions)} of 4 convolutions in int8" in report.format()
    options = ort.SessionOptions()
    options.optimized_model_filepath = str(tmp_path / "optimized.onnx")
    ort.InferenceSession(str(report.path), options, providers=["CPUExecutionProvider"])
    ops = [n.op_type for n in graph_of(tmp_path / "optimized.onnx").node]
    assert ops.count("QLinearConv") == len(report.int8_convolutions)
    strict = export_onnx(run_at_frame_size, tmp_path / "strict.onnx", tolerance_radps=1e-7)
    assert not strict.int8_convolutions and "QuantizeLinear" not in {n.op_type for n in graph_of(strict.path).node}


def test_int8_convolutions_are_chosen_least_harmful_first_within_the_budget():
    from fusionnav.export.quantize import choose_int8_convolutions

    alone = {"a": 4e-4, "b": 1e-4, "c": 9e-4, "d": 2e-4}
    chosen, measured = choose_int8_convolutions(list(alone), lambda names: sum(alone[n] for n in names), 7.5e-4)
    assert measured == alone and chosen == ["b", "d", "a"]  # c alone is over the budget; b + d + a = 7e-4


@pytest.mark.parametrize("modality", ["color", "depth"])
def test_onnx_policy_masks_a_modality_like_torch(run_downscaling, exported_downscaling, onnx_data, modality):
    assert max_error(run_downscaling, exported_downscaling.path, onnx_data, modality) < 1e-5


def test_load_policy_runs_onnx_files_on_onnx_runtime(exported):
    policy = load_policy(exported)
    assert isinstance(policy, OnnxPolicy) and policy.name == "netemb" and policy.modality == "fused"
    assert isinstance(policy, Policy) and policy.input_config == InputConfig(input_hw=(45, 80))


def test_onnx_policy_runs_on_the_providers_asked_for_and_refuses_missing_ones(exported, run_at_frame_size):
    assert load_policy(exported, onnx_providers=["CPUExecutionProvider"]).providers == ["CPUExecutionProvider"]
    assert load_policy(exported, onnx_threads=1).session.get_session_options().intra_op_num_threads == 1
    with pytest.raises(
        UserError, match="TensorrtExecutionProvider is not available .*available: .*CPUExecutionProvider"
    ):
        load_policy(exported, onnx_providers=["TensorrtExecutionProvider", "CPUExecutionProvider"])
    with pytest.raises(UserError, match="is a run directory"):
        load_policy(run_at_frame_size, onnx_providers=["CPUExecutionProvider"])


def test_onnx_policy_rejects_frames_of_another_size(exported):
    policy = OnnxPolicy(exported)
    with pytest.raises(UserError, match="takes 45x80 frames"):
        policy(np.zeros((90, 160, 3), np.uint8), np.zeros((90, 160), np.uint16))


def test_export_names_a_missing_parity_dataset(run_at_frame_size, tmp_path, capsys):
    missing = tmp_path / "gone"
    assert main(["export", str(run_at_frame_size), "--data", str(missing), "--out", str(tmp_path / "m.onnx")]) == 2
    assert f"dataset {missing} does not exist" in capsys.readouterr().err
    assert not (tmp_path / "m.onnx").exists()


def test_export_needs_an_existing_run(tmp_path, capsys):
    assert main(["export", str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_onnx_policy_refuses_files_it_cannot_use(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        OnnxPolicy(tmp_path / "missing.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(UserError, match="not a loadable ONNX model"):
        OnnxPolicy(tmp_path / "junk.onnx")


def test_parity_uses_the_runs_test_split_by_default(run_at_frame_size):
    from fusionnav.export.parity import parity_frames
    from fusionnav.train.run_config import RunConfig

    config = RunConfig.read(run_at_frame_size)
    test_episode = list_episodes(config.data.root)
    test_names = config.data.episodes("test")
    frames = parity_frames(config, None, count=100)
    expected = sum(len(e) for e in test_episode if e.name in test_names)
    assert len(frames) == expected


def test_export_asks_for_a_dataset_when_the_runs_own_is_gone(run_at_frame_size, tmp_path):
    from dataclasses import replace

    from fusionnav.export.parity import parity_frames
    from fusionnav.train.run_config import RunConfig

    config = RunConfig.read(run_at_frame_size)
    with pytest.raises(UserError, match="pass --data DATA"):
        parity_frames(replace(config, data=replace(config.data, root=str(tmp_path / "moved"))), None, count=4)
