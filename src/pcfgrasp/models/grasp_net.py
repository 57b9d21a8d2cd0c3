"""The PCF-Grasp grasp network: completion (frozen) -> first layer -> PointNet++ -> four heads -> grasps.

Pipeline (METHOD.md 1.4-1.7), channels-last, batch ``B``, ``N`` = 1024 input points:

1. ``completion`` (variants ``pcf`` and ``on_completion``): the frozen PCN (or FoldingNet) completes the
   partial cloud: ``(B, 1024, 3)``; it always runs in eval mode under ``torch.no_grad()``.
2. ``first_layer``: per-point features of the grasp points ``xyz0 (B, N0, 3)``:

   - ``pcf``: the PCF-Layer over ``cat(completion, original)`` for every original point (320-d);
   - ``pointnet`` (the paper's "Baseline" / "w/o PCF"): a PointNet++ MSG layer over the original points
     only, every original point a centre (no FPS), the PCF-Layer's radii / nsamples / widths; no
     completion network at all;
   - ``on_completion`` ("b/o completion", our reading of "grasp is directly based on the PCN completion
     points"): the grasp network runs on the completion points: the same MSG layer over the completion
     points, and the completion points are the grasp contacts. The original points only feed the PCN.
3. ``backbone``: SA2 (FPS 512, MSG) -> SA3 (FPS 128, MSG) -> SA4 (group-all) -> FP3 -> FP2 -> FP1,
   giving a 128-d feature per grasp point (Contact-GraspNet's segmentation network).
4. ``heads``: four per-point heads, each Linear 128 -> 128 + BatchNorm + ReLU (+ Dropout) -> Linear:
   baseline (3, L2-normalised), approach (3, Gram-Schmidt against the baseline), score (1 logit),
   width (10 bin logits). With ``config.width_head == "local"`` (beyond the paper) the width logits of
   the best-scored points come from :class:`LocalWidthHead` instead: an MLP over the counts of the
   observed and completion points in a grid in each grasp's frame (baseline, approach, contact).
5. decoding: each grasp point ``c`` with baseline ``b``, approach ``a`` and the value ``w`` of the
   argmax width bin gives the gripper pose (:func:`pcfgrasp.geometry.grasp_poses`) and the commanded
   opening ``min(w + 0.005, 0.08)``.

Construct with :func:`pcfgrasp.models.build_model`; save / load with :func:`pcfgrasp.models.save_model`
and :func:`pcfgrasp.models.load_model`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from pcfgrasp.geometry import WIDTH_BIN_VALUES, grasp_poses, opening_from_width
from pcfgrasp.models.completion import CompletionNet, build_completion
from pcfgrasp.models.config import GraspNetConfig
from pcfgrasp.models.pcf_layer import PCFLayer
from pcfgrasp.models.pointnet2 import (
    FeaturePropagation,
    PointConv,
    SetAbstractionAll,
    SetAbstractionMSG,
    _check_points,
)
from pcfgrasp.ops.grasp_frame import CLOSING_STEP, grasp_frame_occupancy, grid_cells

__all__ = ["STAGES", "GraspHeads", "GraspNet", "GraspNetOutput", "LocalWidthHead", "decode_grasps"]

#: The named stages of :meth:`GraspNet.forward`, in order (reported to its ``stage_hook``).
STAGES: tuple[str, ...] = ("completion", "first_layer", "backbone", "heads", "decode")


def _no_hook(stage: str) -> None:
    del stage

NUM_WIDTH_BINS: int = len(WIDTH_BIN_VALUES)


@dataclass
class GraspNetOutput:
    """Per-point grasp predictions of :class:`GraspNet` (float32 even under bf16 autocast).

    All frames are the network's input frame (the mean-centred camera frame); lengths in metres.

    Attributes:
        points: (B, N, 3) grasp contact points: the input points (``pcf``, ``pointnet``) or the
            completion points (``on_completion``).
        completion: (B, M, 3) completion points, or None for ``pointnet``.
        baseline: (B, N, 3) unit closing directions (from the contact toward the other finger).
        approach: (B, N, 3) unit approach directions, orthogonal to ``baseline``.
        score_logits: (B, N) grasp-success logits.
        width_logits: (B, N, 10) width-bin logits.
        score: (B, N) ``sigmoid(score_logits)``.
        width_bin: (B, N) int64 argmax width bin.
        width: (B, N) contact width of that bin (:data:`pcfgrasp.geometry.WIDTH_BIN_VALUES`).
        opening: (B, N) commanded gripper opening ``min(width + 0.005, 0.08)``.
        poses: (B, N, 4, 4) gripper poses ``T_frame_gripper`` (+z approach, +x closing).
    """

    points: torch.Tensor
    completion: torch.Tensor | None
    baseline: torch.Tensor
    approach: torch.Tensor
    score_logits: torch.Tensor
    width_logits: torch.Tensor
    score: torch.Tensor
    width_bin: torch.Tensor
    width: torch.Tensor
    opening: torch.Tensor
    poses: torch.Tensor

    def as_dict(self) -> dict[str, torch.Tensor | None]:
        """The fields as a dict (same keys)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


def decode_grasps(
    points: torch.Tensor, baseline: torch.Tensor, approach: torch.Tensor, width_logits: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Gripper poses from per-point predictions, using the value of the argmax width bin.

    Args:
        points: (B, N, 3) contact points.
        baseline: (B, N, 3) unit baselines.
        approach: (B, N, 3) approach directions (orthogonalised against ``baseline`` here too).
        width_logits: (B, N, 10) width-bin logits.

    Returns:
        ``(poses (B, N, 4, 4), width_bin (B, N) int64, width (B, N) m, opening (B, N) m)``.
    """
    width_bin = width_logits.argmax(dim=-1)
    values = torch.as_tensor(WIDTH_BIN_VALUES, dtype=points.dtype, device=points.device)
    width = values[width_bin]
    poses = grasp_poses(points, approach, baseline, width)
    return poses, width_bin, width, opening_from_width(width)


class _Head(nn.Module):
    def __init__(self, cin: int, hidden: int, cout: int, dropout: float) -> None:
        super().__init__()
        self.hidden = PointConv(cin, hidden)
        self.dropout = nn.Dropout(dropout) if dropout > 0 else nn.Identity()
        self.out = PointConv(hidden, cout, bn=False, relu=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.dropout(self.hidden(x)))


class GraspHeads(nn.Module):
    """The four per-point heads.

    Args:
        in_channels: per-point feature size (FP1's last width).
        hidden: hidden width of every head (128).
        direction_dropout: drop probability of the baseline and approach heads (0.3 = keep 0.7).
        score_dropout: drop probability of the score head (0.5).
        width_dropout: drop probability of the width head (0).

    :meth:`forward` maps features ``(B, N, C)`` to float32 ``(baseline (B, N, 3) unit,
    approach (B, N, 3) unit and orthogonal to the baseline, score logits (B, N), width logits (B, N, 10))``.
    """

    def __init__(
        self,
        in_channels: int,
        hidden: int = 128,
        direction_dropout: float = 0.3,
        score_dropout: float = 0.5,
        width_dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.baseline = _Head(in_channels, hidden, 3, direction_dropout)
        self.approach = _Head(in_channels, hidden, 3, direction_dropout)
        self.score = _Head(in_channels, hidden, 1, score_dropout)
        self.width = _Head(in_channels, hidden, NUM_WIDTH_BINS, width_dropout)

    def forward(self, feats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        b = F.normalize(self.baseline(feats).float(), dim=-1)
        z2 = self.approach(feats).float()
        a = F.normalize(z2 - (z2 * b).sum(-1, keepdim=True) * b, dim=-1)
        score = self.score(feats).float().squeeze(-1)
        width = self.width(feats).float()
        return b, a, score, width


class LocalWidthHead(nn.Module):
    """Width-bin logits from the points around each grasp, counted in the grasp's own frame.

    Beyond the paper (whose width head reads only the per-point features): for every grasp, the counts
    of each cloud's points in a grid laid out along its closing axis, across it and along its approach
    (:func:`pcfgrasp.ops.grasp_frame.grasp_frame_occupancy`), ``log1p``-compressed, go through
    Linear + BatchNorm + ReLU twice and a last Linear to 10 bin logits. The counts are not
    differentiable: the head learns from them, the direction heads get no gradient through it.

    Args:
        clouds: how many clouds are counted (2: observed and completion points; 1: observed only, for
            the ``pointnet`` variant).
        hidden: width of the two hidden layers.
        closing_step: length of the grid's closing-axis cells, metres (1 cm, the default, for every head
            trained before 2026-12-25; it must divide the grid's 12 cm).

    :meth:`forward` maps contacts, baselines and approaches ``(B, K, 3)`` and ``clouds`` ``(B, M_i, 3)``
    (one frame, metres) to ``(B, K, 10)`` width-bin logits.
    """

    def __init__(self, clouds: int, hidden: int = 256, closing_step: float = CLOSING_STEP) -> None:
        super().__init__()
        if isinstance(clouds, bool) or not isinstance(clouds, int) or clouds < 1:
            raise ValueError(f"clouds: expected a positive number of clouds, got {clouds!r}")
        self.clouds = clouds
        self.closing_step = float(closing_step)
        self.hidden1 = PointConv(clouds * grid_cells(closing_step), hidden)
        self.hidden2 = PointConv(hidden, hidden)
        self.out = PointConv(hidden, NUM_WIDTH_BINS, bn=False, relu=False)

    @staticmethod
    def grid_counts(
        contacts: torch.Tensor,
        baseline: torch.Tensor,
        approach: torch.Tensor,
        clouds: list[torch.Tensor],
        closing_step: float = CLOSING_STEP,
    ) -> torch.Tensor:
        """The head's input: ``log1p`` of every cloud's grid counts, concatenated,
        ``(B, K, clouds * grid_cells(closing_step))`` (96 cells per cloud with the default 1 cm step)."""
        counts = [grasp_frame_occupancy(contacts, baseline, approach, c, closing_step) for c in clouds]
        return torch.log1p(torch.cat(counts, dim=-1))

    def classify(self, grid: torch.Tensor) -> torch.Tensor:
        """Width-bin logits ``(..., 10)`` from :meth:`grid_counts` rows ``(..., clouds * cells)``."""
        return self.out(self.hidden2(self.hidden1(grid)))

    def forward(
        self,
        contacts: torch.Tensor,
        baseline: torch.Tensor,
        approach: torch.Tensor,
        clouds: list[torch.Tensor],
    ) -> torch.Tensor:
        if len(clouds) != self.clouds:
            raise ValueError(f"clouds: expected {self.clouds} point clouds, got {len(clouds)}")
        grid = self.grid_counts(contacts, baseline, approach, clouds, self.closing_step)
        return self.classify(grid).float()


class GraspNet(nn.Module):
    """The grasp network of one variant (see the module docstring).

    Args:
        config: the network configuration (variant, sizes).
        completion: an already built (e.g. trained) completion module to use instead of a new one; it is
            frozen. Its config must equal ``config.completion``.

    Submodules: ``completion`` (None for ``pointnet``), ``first_layer``, ``sa2``, ``sa3``, ``sa4``,
    ``fp3``, ``fp2``, ``fp1``, ``heads``.
    """

    def __init__(self, config: GraspNetConfig, completion: CompletionNet | None = None) -> None:
        super().__init__()
        if not isinstance(config, GraspNetConfig):
            raise ValueError(f"config: expected a GraspNetConfig, got {type(config).__name__}")
        self.config = config
        self.variant = config.variant
        if config.uses_completion:
            if completion is None:
                completion = build_completion(config.completion)
            elif getattr(completion, "config", None) != config.completion:
                raise ValueError("completion: its config differs from config.completion")
            self.completion: CompletionNet | None = completion
            self._freeze_completion()
        else:
            if completion is not None:
                raise ValueError("completion: the 'pointnet' variant has no completion network")
            self.completion = None
        fl = config.first_layer
        if config.variant == "pcf":
            self.first_layer: nn.Module = PCFLayer(fl, pregroup=config.pregroup)
        else:
            self.first_layer = SetAbstractionMSG(0, fl.radii, fl.nsamples, fl.mlps, npoint=None,
                                                 pregroup=config.pregroup)
        c0 = self.first_layer.out_channels
        self.sa2 = SetAbstractionMSG(c0, config.sa2.radii, config.sa2.nsamples, config.sa2.mlps,
                                     npoint=config.sa2.npoint, fps_mode=config.fps_mode,
                                     pregroup=config.pregroup)
        c2 = self.sa2.out_channels
        self.sa3 = SetAbstractionMSG(c2, config.sa3.radii, config.sa3.nsamples, config.sa3.mlps,
                                     npoint=config.sa3.npoint, fps_mode=config.fps_mode,
                                     pregroup=config.pregroup)
        c3 = self.sa3.out_channels
        self.sa4 = SetAbstractionAll(c3, config.sa4)
        self.fp3 = FeaturePropagation((self.sa4.out_channels, c3), config.fp3)
        self.fp2 = FeaturePropagation((self.fp3.out_channels, c2), config.fp2)
        self.fp1 = FeaturePropagation((self.fp2.out_channels, c0), config.fp1)
        self.heads = GraspHeads(self.fp1.out_channels, config.head_width, config.direction_dropout,
                                config.score_dropout, config.width_dropout)
        self.local_width: LocalWidthHead | None = None
        if config.width_head == "local":
            self.local_width = LocalWidthHead(2 if config.uses_completion else 1, config.local_width_hidden,
                                              config.local_width_closing_step)

    # ------------------------------------------------------------------------------- freezing

    def _freeze_completion(self) -> None:
        assert self.completion is not None
        self.completion.requires_grad_(False)
        self.completion.eval()

    def train(self, mode: bool = True) -> GraspNet:
        """Set training mode; the completion network always stays in eval mode (frozen)."""
        super().train(mode)
        if self.completion is not None:
            self.completion.eval()
        return self

    def trainable_parameters(self) -> list[nn.Parameter]:
        """The parameters an optimiser should update (everything but the frozen completion)."""
        return [p for p in self.parameters() if p.requires_grad]

    def load_completion_state(self, state: dict[str, torch.Tensor]) -> None:
        """Replace the completion weights (a completion network's state dict) and keep them frozen."""
        if self.completion is None:
            raise ValueError("state: the 'pointnet' variant has no completion network")
        self.completion.load_state_dict(state, strict=True)
        self._freeze_completion()

    # --------------------------------------------------------------------------------- stages

    def complete(self, points: torch.Tensor) -> torch.Tensor | None:
        """Stage 1: the frozen completion ``(B, M, 3)`` (float32), or None for ``pointnet``."""
        if self.completion is None:
            return None
        with torch.no_grad():
            return self.completion(points).float()

    def point_features(
        self, points: torch.Tensor, completion: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Stage 2: the grasp points ``xyz0 (B, N0, 3)`` and their first-layer features ``(B, N0, C0)``."""
        if self.variant == "pcf":
            assert completion is not None
            return points, self.first_layer(points, completion)
        xyz0 = points if self.variant == "pointnet" else completion
        assert xyz0 is not None
        _, feats = self.first_layer(xyz0)
        return xyz0, feats

    def backbone(self, xyz0: torch.Tensor, feats0: torch.Tensor) -> torch.Tensor:
        """Stage 3: SA2 -> SA3 -> SA4 -> FP3 -> FP2 -> FP1: ``(B, N0, fp1[-1])`` per-point features."""
        xyz2, f2 = self.sa2(xyz0, feats0)
        xyz3, f3 = self.sa3(xyz2, f2)
        xyz4, f4 = self.sa4(xyz3, f3)
        f3 = self.fp3(xyz3, xyz4, f3, f4)
        f2 = self.fp2(xyz2, xyz3, f2, f3)
        return self.fp1(xyz0, xyz2, feats0, f2)

    def forward(
        self, points: torch.Tensor, stage_hook: Callable[[str], None] | None = None
    ) -> GraspNetOutput:
        """Predict one grasp per grasp point.

        Args:
            points: (B, N, 3) the ``num_points`` (1024) FPS-sampled, mean-centred object points in the
                camera frame, metres, float32.
            stage_hook: called with each stage's name (:data:`STAGES`) as soon as that stage is done,
                e.g. to time the stages.

        Returns:
            A :class:`GraspNetOutput` (all tensors float32).
        """
        _check_points(points, "points")
        hook = stage_hook or _no_hook
        points = points.float()
        completion = self.complete(points)
        hook("completion")
        xyz0, feats0 = self.point_features(points, completion)
        hook("first_layer")
        feats = self.backbone(xyz0, feats0)
        hook("backbone")
        baseline, approach, score_logits, width_logits = self.heads(feats)
        xyz0 = xyz0.float()
        if self.local_width is not None:
            width_logits = self.local_widths(points, completion, xyz0, baseline, approach, score_logits,
                                             width_logits)
        hook("heads")
        poses, width_bin, width, opening = decode_grasps(xyz0, baseline, approach, width_logits)
        hook("decode")
        return GraspNetOutput(
            points=xyz0,
            completion=completion,
            baseline=baseline,
            approach=approach,
            score_logits=score_logits,
            width_logits=width_logits,
            score=torch.sigmoid(score_logits),
            width_bin=width_bin,
            width=width,
            opening=opening,
            poses=poses,
        )

    def local_widths(
        self,
        points: torch.Tensor,
        completion: torch.Tensor | None,
        xyz0: torch.Tensor,
        baseline: torch.Tensor,
        approach: torch.Tensor,
        score_logits: torch.Tensor,
        width_logits: torch.Tensor,
    ) -> torch.Tensor:
        """Width logits ``(B, N0, 10)`` with those of the best-scored points from :attr:`local_width`.

        Args:
            points: (B, N, 3) the input points; completion: (B, M, 3) or None (``pointnet``).
            xyz0: (B, N0, 3) the grasp points; baseline, approach: (B, N0, 3) their predicted directions.
            score_logits: (B, N0) which points count as best (``config.local_width_points`` of them in
                eval mode; every point in training mode or when that number is 0).
            width_logits: (B, N0, 10) the ``"features"`` head's logits, kept for the other points.
        """
        assert self.local_width is not None
        clouds = [points.float()] if completion is None else [points.float(), completion.float()]
        n0 = xyz0.shape[1]
        k = self.config.local_width_points
        if self.training or k == 0 or k >= n0:
            return self.local_width(xyz0, baseline.detach(), approach.detach(), clouds)
        idx = score_logits.topk(k, dim=1).indices

        def take(x: torch.Tensor) -> torch.Tensor:
            return torch.gather(x, 1, idx[..., None].expand(-1, -1, x.shape[-1]))

        best = self.local_width(take(xyz0), take(baseline), take(approach), clouds)
        return width_logits.scatter(1, idx[..., None].expand(-1, -1, NUM_WIDTH_BINS), best)

    @torch.inference_mode()
    def predict(self, points: torch.Tensor, bf16: bool = False) -> GraspNetOutput:
        """Inference: eval mode, no autograd, optionally bf16 autocast (where the device supports it).

        The caller's train/eval mode is restored afterwards. For the fastest path first call
        :func:`pcfgrasp.models.prepare_for_inference` (BatchNorm folding + pre-grouping) once.
        """
        from pcfgrasp.models.fast import autocast_context

        was_training = self.training
        self.eval()
        try:
            with autocast_context(bf16, points.device):
                return self(points)
        finally:
            self.train(was_training)
