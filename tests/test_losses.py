"""The training loss: plain MSE, turn-weighted MSE, and the view-ray auxiliary term."""

import torch

from fusionnav.models import build_model, make_config
from fusionnav.train.loop import ImitationModule

SIZES = {"trunk_channels": [4, 4], "embed_dim": 8, "head_dims": [8, 6]}


def _batch(with_rays=False):
    generator = torch.Generator().manual_seed(0)
    color, depth = torch.rand(5, 3, 8, 12, generator=generator), torch.rand(5, 1, 8, 12, generator=generator)
    labels = torch.tensor([0.0, 0.05, -0.15, 0.3, -0.5])
    return (color, depth, labels, torch.rand(5, 7, generator=generator)) if with_rays else (color, depth, labels)


def _module(**kwargs):
    torch.manual_seed(0)
    net = build_model(make_config("netemb", input_hw=(8, 12), **SIZES))
    module = ImitationModule(net, 1e-3, **kwargs)
    module.log = lambda *args, **kw: None  # no trainer attached
    return module.eval()


def test_without_options_the_training_loss_is_the_plain_mse():
    module, batch = _module(), _batch()
    expected = torch.mean((module.net(batch[0], batch[1]) - batch[2]) ** 2)
    assert torch.allclose(module.training_step(batch, 0), expected)


def test_turn_weighting_weighs_each_sample_by_one_plus_k_times_its_turn_rate():
    module, batch = _module(turn_weight_per_radps=10.0), _batch()
    errors = (module.net(batch[0], batch[1]) - batch[2]) ** 2
    weights = torch.tensor([1.0, 1.5, 2.5, 4.0, 6.0])
    assert torch.allclose(module.training_step(batch, 0), (weights * errors).sum() / weights.sum())
    assert not torch.allclose(module.training_step(batch, 0), errors.mean())
    assert torch.allclose(module._losses(batch)[0], errors.mean())  # validation stays the plain MSE


def test_the_ray_term_adds_its_weight_times_the_rays_mse_to_the_command_loss():
    module, batch = _module(view_ray_weight=0.5, view_ray_count=7), _batch(with_rays=True)
    hidden = module.net.last_hidden(batch[0], batch[1])
    command = torch.mean((module.net.head[-1](hidden).squeeze(-1) - batch[2]) ** 2)
    rays = torch.mean((module.view_ray_head(hidden) - batch[3]) ** 2)
    assert torch.allclose(module.net.head[-1](hidden).squeeze(-1), module.net(batch[0], batch[1]))
    assert torch.allclose(module.training_step(batch, 0), command + 0.5 * rays)
    assert torch.allclose(module._losses(batch)[1], rays)
