import pytest
import torch

from fusionnav import paper
from fusionnav.cli import main
from fusionnav.errors import UserError
from fusionnav.models import build_model, count_trainable_parameters, make_config


def test_netemb_has_21_040_049_parameters():
    assert count_trainable_parameters(build_model("netemb")) == 21_040_049 == paper.NETEMB_PARAMETERS


def test_netconemb_has_28_229_233_parameters_and_netemb_about_25_percent_fewer():
    netconemb = count_trainable_parameters(build_model("netconemb"))
    assert netconemb == 28_229_233
    assert 0.24 < 1 - 21_040_049 / netconemb < 0.27


def test_netgated_has_about_20_2_million_parameters():
    assert 20.1e6 < count_trainable_parameters(build_model("netgated")) < 20.3e6


@pytest.mark.parametrize("name", ["netemb", "netconemb", "netgated"])
@pytest.mark.parametrize("height,width", [(90, 160), (48, 80), (120, 212)])
def test_forward_at_other_input_sizes_gives_one_angular_velocity_per_sample(name, height, width):
    model = build_model(
        make_config(name, input_hw=(height, width), trunk_channels=(4, 8, 8, 8), embed_dim=16, head_dims=(8, 4))
    )
    out = model(torch.rand(3, 3, height, width), torch.rand(3, 1, height, width))
    assert out.shape == (3,)


def test_netgated_returns_gate_weights_that_sum_to_one():
    model = build_model(make_config("netgated", input_hw=(48, 80), trunk_channels=(4, 8, 8, 8), embed_dim=16))
    out, gates = model.forward_with_gates(torch.rand(5, 3, 48, 80), torch.rand(5, 1, 48, 80))
    assert out.shape == (5,) and gates.shape == (5, 2)
    assert torch.allclose(gates.sum(1), torch.ones(5))


def test_unknown_model_name_is_a_user_error():
    with pytest.raises(UserError, match="unknown model 'resnet'"):
        build_model("resnet")


def test_models_command_lists_each_net_with_its_count(capsys):
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    assert "21,040,049" in out and "28,229,233" in out and "netgated" in out and "3x90x160" in out


def test_registry_holds_exactly_the_names_the_cli_offers():
    from fusionnav.models import MODEL_NAMES, MODELS
    from fusionnav.models.registry import DISPLAY_NAMES

    assert tuple(MODELS) == MODEL_NAMES == tuple(DISPLAY_NAMES)


@pytest.mark.parametrize("name", ["netemb", "netconemb", "netgated"])
def test_an_input_repeated_with_batch_stride_0_trains_as_the_same_images_stacked(name):
    """A single-modality net's zeroed input goes through its trunk once (Trunk.forward): same outputs and
    gradients as the full batch, in training mode, where batch norm uses the batch's statistics."""
    torch.manual_seed(0)
    config = make_config(name, input_hw=(45, 80), trunk_channels=(4, 8, 8, 8), embed_dim=16, head_dims=(8, 4))
    stacked, repeated = build_model(config).train(), build_model(config).train()
    repeated.load_state_dict(stacked.state_dict())
    color, one_depth = torch.rand(6, 3, 45, 80), torch.rand(1, 1, 45, 80)
    batch_sizes = []
    repeated.depth_trunk.layers[0].register_forward_hook(lambda _, inputs, __: batch_sizes.append(len(inputs[0])))
    out_stacked = stacked(color, one_depth.repeat(6, 1, 1, 1))
    out_repeated = repeated(color, one_depth.expand(6, 1, 45, 80))
    assert batch_sizes == [1]  # the depth trunk ran on the one image
    (out_stacked**2).sum().backward()
    (out_repeated**2).sum().backward()
    assert torch.allclose(out_stacked, out_repeated, atol=1e-5)
    for (what, a), b in zip(stacked.named_parameters(), repeated.parameters()):
        if what.endswith("bias") and "trunk" in what and what.split(".")[-2] in ("0", "4", "8", "12"):
            continue  # a convolution's bias before batch norm: its gradient is 0, so only rounding is left
        assert torch.allclose(a.grad, b.grad, atol=1e-6, rtol=1e-3), what
    for a, b in zip(stacked.buffers(), repeated.buffers()):
        # batch norm's running statistics: the variance's n/(n-1) correction counts one image's pixels
        assert torch.allclose(a.float(), b.float(), rtol=1e-2, atol=1e-6)


@pytest.mark.parametrize("name", ["netemb", "netconemb", "netgated"])
def test_training_pools_before_the_relu_and_gets_exactly_the_layer_order_numbers(name):
    """In training a trunk runs ReLU after the max-pool (faster): outputs, gradients and batch-norm statistics
    are bit for bit those of its layers in their stored order, which evaluation and export run."""
    torch.manual_seed(0)
    config = make_config(name, input_hw=(45, 80), trunk_channels=(4, 8, 8, 8), embed_dim=16, head_dims=(8, 4))
    swapped, ordered = build_model(config).train(), build_model(config).train()
    ordered.load_state_dict(swapped.state_dict())
    for trunk in (ordered.color_trunk, ordered.depth_trunk):
        trunk.forward = lambda image, layers=trunk.layers: layers(image).flatten(1)
    color, depth = (
        torch.rand(6, 3, 45, 80) - 0.5,
        torch.rand(6, 1, 45, 80) - 0.5,
    )  # many windows without a positive value
    relu_widths = []
    swapped.color_trunk.layers[2].register_forward_hook(
        lambda module, inputs, _: relu_widths.append(inputs[0].shape[-1])
    )
    out_swapped, out_ordered = swapped(color, depth), ordered(color, depth)
    (out_swapped**2).sum().backward()
    (out_ordered**2).sum().backward()
    assert torch.equal(out_swapped, out_ordered)
    for (what, a), b in zip(swapped.named_parameters(), ordered.parameters()):
        assert torch.equal(a.grad, b.grad), what
    for a, b in zip(swapped.buffers(), ordered.buffers()):
        assert torch.equal(a, b)
    swapped.eval()  # evaluation runs the stored order itself
    swapped(color, depth)
    assert relu_widths == [40, 80]  # the first ReLU saw pooled activations in training, full-width ones in evaluation
