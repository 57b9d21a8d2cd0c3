"""The PCF-Layer: shape features from the completion, mapped onto the original points (METHOD.md 1.5).

For each of the ``N`` (1024) original points (the centres; no FPS) and each scale ``s``, ball-query the
``N + M`` (2048) support points ``cat(completion, original)`` at radius ``r_s`` (0.04, 0.08, 0.16 m)
for at most ``K_s`` (64, 64, 128) neighbours, take the neighbours' xyz relative to the centre, run a
shared MLP (Linear + BatchNorm + ReLU per layer; (32, 32, 64), (64, 64, 128), (64, 96, 128)) and max-pool
over the neighbours. The scales are concatenated: a 320-d feature per original point.

The support set has no features of its own: only relative coordinates enter the MLPs, so the feature
describes the local shape of the (completed) object around each observed point. Which support points a
ball keeps depends on their order (the ball query keeps the first ``K_s`` hits by index):
:attr:`~pcfgrasp.models.config.PCFLayerConfig.support_order`.
"""

from __future__ import annotations

import functools

import torch
from torch import nn

from pcfgrasp.models.config import PCFLayerConfig
from pcfgrasp.models.pointnet2 import SetAbstractionMSG, _check_points

__all__ = ["PCFLayer"]


@functools.lru_cache(maxsize=16)
def _interleave_order(m: int, n: int) -> torch.Tensor:
    """``(m + n,)`` permutation of ``cat(first (m), second (n))`` that merges the two by fractional
    position ``(i + 0.5) / size`` (stable: the first set wins ties)."""
    first = (torch.arange(m, dtype=torch.float64) + 0.5) / m
    second = (torch.arange(n, dtype=torch.float64) + 0.5) / n
    return torch.sort(torch.cat([first, second]), stable=True).indices


class PCFLayer(nn.Module):
    """Point Completion to Feature layer.

    Args:
        config: radii, nsamples, MLP widths and the support-set order.
        pregroup: apply each scale's first layer before grouping (same function, faster).

    Attributes:
        out_channels: feature size per original point (320 for the paper numbers).
    """

    def __init__(self, config: PCFLayerConfig | None = None, pregroup: bool = True) -> None:
        super().__init__()
        config = config or PCFLayerConfig()
        if not isinstance(config, PCFLayerConfig):
            raise ValueError(f"config: expected a PCFLayerConfig, got {type(config).__name__}")
        self.config = config
        self.msg = SetAbstractionMSG(
            0, config.radii, config.nsamples, config.mlps, npoint=None, pregroup=pregroup
        )
        self.out_channels = self.msg.out_channels

    def support(self, points: torch.Tensor, completion: torch.Tensor) -> torch.Tensor:
        """The concatenated support set ``(B, N + M, 3)`` in :attr:`config.support_order`.

        ``"interleaved"`` orders the points by their fractional position in their own set,
        ``(i + 0.5) / N`` for original point ``i`` and ``(j + 0.5) / M`` for completion point ``j``
        (completion first on ties): with ``N == M`` the two alternate, completion point first.
        """
        completion = completion.to(points.dtype)
        order = self.config.support_order
        if order == "completion_first":
            return torch.cat([completion, points], dim=1)
        if order == "original_first":
            return torch.cat([points, completion], dim=1)
        merged = torch.cat([completion, points], dim=1)
        return merged[:, _interleave_order(completion.shape[1], points.shape[1]).to(points.device)]

    def forward(self, points: torch.Tensor, completion: torch.Tensor) -> torch.Tensor:
        """Shape features of the original points.

        Args:
            points: (B, N, 3) original (observed) points, mean-centred camera frame, metres.
            completion: (B, M, 3) completed points in the same frame.

        Returns:
            (B, N, out_channels) features, one per original point, in the order of ``points``.
        """
        _check_points(points, "points")
        _check_points(completion, "completion")
        if completion.shape[0] != points.shape[0]:
            raise ValueError(
                f"completion: batch size {completion.shape[0]} differs from points' {points.shape[0]}"
            )
        _, feats = self.msg(self.support(points, completion), None, centers=points)
        return feats
