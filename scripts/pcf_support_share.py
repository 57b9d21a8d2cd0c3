"""Which points the PCF-Layer's balls keep: the share of completion points among the grouped neighbours.

For every support order, on views of a data split, with a trained pcf network's completion and its
PCF-Layer numbers (radii, nsamples): per scale, the share of completion points among the ``nsample``
neighbours the ball query keeps, next to their share among all support points inside the ball.

    python scripts/pcf_support_share.py runs/v2s_compact_pcf/best --data data/grasp_v2 --split val
"""

from __future__ import annotations

import argparse
import dataclasses

import torch

from pcfgrasp.models.build import load_model
from pcfgrasp.models.config import SUPPORT_ORDERS, PCFLayerConfig
from pcfgrasp.models.pcf_layer import PCFLayer
from pcfgrasp.ops.ball_query import ball_query_multi
from pcfgrasp.training.dataset import TrainingSamples, ViewDataset


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", help="a pcf network (run, checkpoint or .safetensors with its completion)")
    ap.add_argument("--data", required=True, help="data directory")
    ap.add_argument("--split", default="val")
    ap.add_argument("--views", type=int, default=24, help="views, evenly spread over the split (default 24)")
    args = ap.parse_args()
    net = load_model(args.checkpoint).eval()
    if net.config.variant != "pcf":
        ap.error(f"checkpoint: expected a pcf network, got the {net.config.variant!r} variant")
    data = TrainingSamples(ViewDataset(args.data, args.split))
    step = max(1, len(data) // args.views)
    views = list(range(0, len(data), step))[: args.views]
    points = torch.stack([torch.as_tensor(data[i]["points"]) for i in views])
    with torch.no_grad():
        completion = net.complete(points.float())
    cfg: PCFLayerConfig = net.config.first_layer
    print(f"{len(points)} {args.split} views; radii {cfg.radii}, nsamples {cfg.nsamples}")
    for order in SUPPORT_ORDERS:
        layer = PCFLayer(dataclasses.replace(cfg, support_order=order))
        # mark the completion points by a coordinate offset far beyond every ball, then undo it
        marked = layer.support(points, completion + 100.0)
        is_completion = marked[0, :, 0] > 50.0
        support = torch.where(is_completion[None, :, None], marked - 100.0, marked)
        groups = ball_query_multi(points, support, cfg.radii, cfg.nsamples)
        cells = []
        for r, idx in zip(cfg.radii, groups, strict=True):
            kept = float(is_completion[idx].float().mean())
            inside = torch.cdist(points, support) < r
            in_ball = float(((inside & is_completion).sum(-1) / inside.sum(-1)).float().mean())
            cells.append(f"r {r:g}: kept {kept:.3f} (in the ball {in_ball:.3f})")
        print(f"{order:17s} " + "; ".join(cells))


if __name__ == "__main__":
    main()
