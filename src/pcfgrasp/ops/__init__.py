"""Batched point-cloud operators in pure PyTorch (CPU and CUDA, no compiled extensions of our own).

All tensors are channels-last: points are ``(B, N, 3)`` in metres, features ``(B, N, C)``; indices are
int64. Every function validates its arguments and raises :class:`ValueError` naming the bad one.

- :func:`farthest_point_sample`: ``(B, N, 3) -> (B, n)`` FPS indices starting at 0 (PointNet++;
  ``mode="fast"``: QuickFPS via fpsample on the CPU).
- :func:`ball_query` / :func:`ball_query_multi`: PointNet++ ball query, one radius or several radii
  sharing one distance computation (the PCF-Layer's query).
- :func:`knn`: exact k nearest neighbours, squared distances ascending.
- :func:`nearest_point`: the exact nearest point (lowest index among ties), ranked by a matrix product and
  proven against its rounding-error bound (labels from thousands of contacts).
- :func:`group`: gather ``(B, N, C)`` rows by ``(B, M, K)`` indices, differentiable.
- :func:`three_nn_interpolate`: PointNet++ feature propagation (inverse-distance weights).
- :func:`chamfer_distance`: CD-L1 (PCN) / CD-L2, differentiable.
- :func:`pairwise_sqdist`, :func:`nearest_neighbors`: the exact distance kernel and NN indices.
- :func:`grasp_frame_occupancy`: ``(B, N)`` grasps x ``(B, M, 3)`` points -> ``(B, N, 96)`` point counts in
  a grid in each grasp's frame (the local width head's input).
"""

from __future__ import annotations

from pcfgrasp.ops.ball_query import ball_query, ball_query_multi
from pcfgrasp.ops.chamfer import chamfer_distance, nearest_neighbors
from pcfgrasp.ops.fps import farthest_point_sample, kdline_height
from pcfgrasp.ops.grasp_frame import grasp_frame_occupancy
from pcfgrasp.ops.group import group
from pcfgrasp.ops.interpolate import three_nn_interpolate
from pcfgrasp.ops.knn import knn, nearest_point, pairwise_sqdist

__all__ = [
    "ball_query",
    "ball_query_multi",
    "chamfer_distance",
    "farthest_point_sample",
    "grasp_frame_occupancy",
    "group",
    "kdline_height",
    "knn",
    "nearest_neighbors",
    "nearest_point",
    "pairwise_sqdist",
    "three_nn_interpolate",
]
