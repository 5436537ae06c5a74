"""NetEmb, NetConEmb and NetGated: two per-modality CNN trunks and three ways to fuse them.

The three nets share one trunk class and one head class; they differ only at the fusion point,
as in the paper. Layer sizes are the reconstruction in docs/networks.md (the paper gives the
topology, the FC-1440 embedding and NetEmb's parameter count, not every layer), and every size
is a config field.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from torch import nn

from fusionnav.models.registry import MODEL_NAMES, SUMMARIES


@dataclass
class ModelConfig:
    """Sizes shared by all three nets. Input is color (3, H, W) and depth (1, H, W)."""

    input_hw: tuple[int, int] = (90, 160)
    trunk_channels: tuple[int, ...] = (32, 64, 128, 128)
    embed_dim: int = 1440  # per-modality embedding (NetEmb, NetGated)
    head_dims: tuple[int, ...] = (712, 100)  # FC layers between fusion and the output layer
    dropout: float = 0.0  # on the FC layers
    # () : the paper's 1-unit regression output. Rates (rad/s, increasing): one logit per rate, trained
    # by cross-entropy on the nearest rate, and the command is the most likely rate (beyond the paper)
    turn_classes_radps: tuple[float, ...] = ()

    name = "base"

    def to_json(self) -> dict:
        return {"name": self.name, **asdict(self)}


@dataclass
class NetEmbConfig(ModelConfig):
    name = "netemb"


@dataclass
class NetConEmbConfig(ModelConfig):
    fusion_dims: tuple[int, ...] = (2048,)  # FC layers right after concatenating the trunks
    name = "netconemb"


@dataclass
class NetGatedConfig(ModelConfig):
    gate_hidden: int = 64
    name = "netgated"


class Trunk(nn.Module):
    """Per-modality feature extractor: [Conv3x3 -> BatchNorm -> ReLU -> MaxPool2] per stage."""

    def __init__(self, in_channels: int, channels: tuple[int, ...]):
        super().__init__()
        layers: list[nn.Module] = []
        for out_channels in channels:
            layers += [
                nn.Conv2d(in_channels, out_channels, 3, padding=1),
                nn.BatchNorm2d(out_channels),
                nn.ReLU(inplace=True),
                nn.MaxPool2d(2),
            ]
            in_channels = out_channels
        # channels-last runs CPU convolutions and pooling ~1.5x faster; the math is unchanged
        self.layers = nn.Sequential(*layers).to(memory_format=torch.channels_last)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, C*h*w), e.g. (B, 6400) at 90x160.

        A batch that is one image repeated, held with batch stride 0 (`expand`, as training passes
        a single-modality net's zeroed input), goes through the layers once: batch-norm statistics
        over identical images are those of one image, so the outputs and gradients are the same up
        to rounding. Only the running variance's n/(n-1) correction then counts one image's pixels,
        not the batch's: 0.03-2 % larger per stage at 45x80 (the last stage normalizes 5x10 pixels)."""
        if image.shape[0] > 1 and image.stride(0) == 0 and self._one_image_normalizes(image):
            return self.forward(image[:1]).expand(image.shape[0], -1)
        features = image.contiguous(memory_format=torch.channels_last)
        if not self.training:  # the Conv -> BatchNorm -> ReLU -> MaxPool order that export/quantize.py recognises
            return self.layers(features).flatten(1)
        # in training the ReLU runs after the max-pool, on a quarter of the values: max and ReLU commute,
        # so the outputs are the same numbers and so are the gradients (both orders route each window's
        # gradient to its first maximum, and ReLU's zero gradient at x <= 0 covers a window with no
        # positive value); a quick-scale training step takes about 10 % less time (README, "Training")
        for conv, norm, relu, pool in zip(*[iter(self.layers)] * 4):
            features = relu(pool(norm(conv(features))))
        return features.flatten(1)

    def _one_image_normalizes(self, image: torch.Tensor) -> bool:
        """Does one image give batch norm more than one value per channel at every stage?"""
        stages = sum(isinstance(layer, nn.MaxPool2d) for layer in self.layers)
        return (image.shape[-2] >> (stages - 1)) * (image.shape[-1] >> (stages - 1)) > 1

    @staticmethod
    def output_features(config: ModelConfig) -> int:
        h, w = config.input_hw
        for _ in config.trunk_channels:
            h, w = h // 2, w // 2
        if h == 0 or w == 0:
            raise ValueError(f"input {config.input_hw} is too small for {len(config.trunk_channels)} pooling stages")
        return config.trunk_channels[-1] * h * w


def mlp(in_features: int, dims: tuple[int, ...], dropout: float, final_activation: bool) -> nn.Sequential:
    """FC stack with ReLU (and optional dropout) between layers."""
    layers: list[nn.Module] = []
    for i, out_features in enumerate(dims):
        layers.append(nn.Linear(in_features, out_features))
        if i < len(dims) - 1 or final_activation:
            layers.append(nn.ReLU(inplace=True))
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
        in_features = out_features
    return nn.Sequential(*layers)


class FusionNet(nn.Module):
    """Two trunks, a fusion step (the subclass's), and a head to angular velocity.

    The head's output layer is the paper's one unit (regression), or, with
    `config.turn_classes_radps`, one logit per turn rate: the command is then the most likely rate.
    A teleoperator's few discrete rates are a choice between keys, and where the demonstrations hold
    two ways past something (left or right of an obstacle; mirroring makes a centred one exactly
    ambiguous) a regression learns their mean, straight ahead, while the most likely class is one of
    the two ways.
    """

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.color_trunk = Trunk(3, config.trunk_channels)
        self.depth_trunk = Trunk(1, config.trunk_channels)
        self.trunk_features = Trunk.output_features(config)
        classes = config.turn_classes_radps
        self.output_units = len(classes) or 1
        # from the config, not the weights file (runs saved before classes existed load unchanged)
        self.register_buffer("turn_rates_radps", torch.tensor(classes, dtype=torch.float32), persistent=False)

    def fuse(self, color_features: torch.Tensor, depth_features: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, color: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """color (B, 3, H, W), depth (B, 1, H, W) -> angular velocity (B,) in rad/s."""
        return self.command(self.outputs(color, depth))

    def outputs(self, color: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """What the output layer gives: (B, 1) angular velocity, or (B, classes) turn-rate logits."""
        return self.head[-1](self.last_hidden(color, depth))

    def command(self, outputs: torch.Tensor) -> torch.Tensor:
        """Output-layer values -> angular velocity (B,) rad/s: the regression, or the most likely rate."""
        if self.output_units == 1:
            return outputs[:, 0]
        return self.turn_rates_radps[outputs.argmax(dim=1)]

    def saliency_score(self, outputs: torch.Tensor) -> torch.Tensor:
        """A differentiable score per sample (B,) of the output layer's values, whose input gradient
        saliency maps show: the regression's command, or the logit of the chosen rate (a class's
        score, as for classifiers)."""
        if self.output_units == 1:
            return outputs[:, 0]
        return outputs.gather(1, outputs.argmax(dim=1, keepdim=True))[:, 0]

    def turn_class_of(self, angular_velocity_radps: torch.Tensor) -> torch.Tensor:
        """Labels (B,) rad/s -> the index of the nearest turn rate (B,) (classes only)."""
        rates = self.turn_rates_radps
        return torch.bucketize(angular_velocity_radps, (rates[1:] + rates[:-1]) / 2)

    def last_hidden(self, color: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """The activations that the output layer reads, (B, head_dims[-1]) (an auxiliary
        target can be trained on them; `fusionnav.train.loop`)."""
        fused = self.fuse(self.color_trunk(color), self.depth_trunk(depth))
        return self.head[:-1](fused)


class NetEmb(FusionNet):
    """Each modality is embedded to FC-`embed_dim` first; the embeddings are concatenated."""

    def __init__(self, config: NetEmbConfig):
        super().__init__(config)
        self.color_embed = mlp(self.trunk_features, (config.embed_dim,), config.dropout, final_activation=True)
        self.depth_embed = mlp(self.trunk_features, (config.embed_dim,), config.dropout, final_activation=True)
        self.head = mlp(
            2 * config.embed_dim, (*config.head_dims, self.output_units), config.dropout, final_activation=False
        )

    def fuse(self, color_features, depth_features):
        return torch.cat([self.color_embed(color_features), self.depth_embed(depth_features)], dim=1)  # (B, 2880)


class NetConEmb(FusionNet):
    """The flattened trunk outputs are concatenated right after feature extraction."""

    def __init__(self, config: NetConEmbConfig):
        super().__init__(config)
        self.fusion = mlp(2 * self.trunk_features, config.fusion_dims, config.dropout, final_activation=True)
        self.head = mlp(
            config.fusion_dims[-1], (*config.head_dims, self.output_units), config.dropout, final_activation=False
        )

    def fuse(self, color_features, depth_features):
        return self.fusion(torch.cat([color_features, depth_features], dim=1))  # (B, 12800) -> (B, 2048)


class NetGated(FusionNet):
    """Gated fusion (Patel et al. 2019): a gate MLP weighs the two embeddings, weights sum to 1.

    `last_gate_weights` holds the (B, 2) [color, depth] weights of the latest forward pass.
    """

    def __init__(self, config: NetGatedConfig):
        super().__init__(config)
        self.color_embed = mlp(self.trunk_features, (config.embed_dim,), config.dropout, final_activation=True)
        self.depth_embed = mlp(self.trunk_features, (config.embed_dim,), config.dropout, final_activation=True)
        self.gate = mlp(2 * config.embed_dim, (config.gate_hidden, 2), 0.0, final_activation=False)
        self.head = mlp(
            config.embed_dim, (*config.head_dims, self.output_units), config.dropout, final_activation=False
        )
        self.last_gate_weights: torch.Tensor | None = None

    def fuse(self, color_features, depth_features):
        color_embedding = self.color_embed(color_features)  # (B, 1440)
        depth_embedding = self.depth_embed(depth_features)
        weights = torch.softmax(self.gate(torch.cat([color_embedding, depth_embedding], dim=1)), dim=1)  # (B, 2)
        self.last_gate_weights = weights.detach()
        return weights[:, :1] * color_embedding + weights[:, 1:] * depth_embedding

    def forward_with_gates(self, color, depth) -> tuple[torch.Tensor, torch.Tensor]:
        angular_velocity = self.forward(color, depth)
        return angular_velocity, self.last_gate_weights


@dataclass
class ModelSpec:
    config_class: type[ModelConfig]
    model_class: type[FusionNet]
    summary: str = field(default="")


_CLASSES = {
    "netemb": (NetEmbConfig, NetEmb),
    "netconemb": (NetConEmbConfig, NetConEmb),
    "netgated": (NetGatedConfig, NetGated),
}
MODELS: dict[str, ModelSpec] = {name: ModelSpec(*_CLASSES[name], SUMMARIES[name]) for name in MODEL_NAMES}
