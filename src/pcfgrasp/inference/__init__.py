"""Inference building blocks of the grasp planner, independent of the network.

- :mod:`pcfgrasp.inference.preprocess`  depth -> object points -> 1024 centred FPS points
- :mod:`pcfgrasp.inference.filters`     the paper's score filter; Panda reachability (IK) and
  collision checks; the closing check (object points between the open fingers)
- :mod:`pcfgrasp.inference.select`      top-k and Contact-GraspNet's spread-out top-k
- :mod:`pcfgrasp.inference.io`          input readers (npz/npy, depth PNG, PLY/PCD/XYZ) and result
  writers (JSON, NPZ, GraspNet-API array)

Frames: the network works in the mean-centred camera frame; everything here takes camera-frame
(un-centred) poses unless it says otherwise. Units are metres and radians.
"""

from pcfgrasp.inference.filters import (
    IKSolution,
    PandaIK,
    closing_filter,
    closing_region_counts,
    collision_counts,
    collision_filter,
    direction_scores,
    gripper_boxes,
    pregrasp_poses,
    reachability_filter,
    score_filter,
)
from pcfgrasp.inference.io import (
    InputData,
    graspnet_to_poses,
    load_input,
    poses_to_graspnet,
    read_intrinsics,
    read_pcd,
    read_point_cloud,
    read_results,
    write_depth_png,
    write_pcd,
    write_point_cloud,
    write_results,
)
from pcfgrasp.inference.preprocess import (
    PreprocessConfig,
    adaptive_outlier_mask,
    object_points_from_depth,
    prepare_points,
    remove_radius_outliers,
    uncenter_poses,
)
from pcfgrasp.inference.select import farthest_point_order, select_grasps, top_k

__all__ = [
    "IKSolution",
    "InputData",
    "PandaIK",
    "PreprocessConfig",
    "adaptive_outlier_mask",
    "closing_filter",
    "closing_region_counts",
    "collision_counts",
    "collision_filter",
    "direction_scores",
    "farthest_point_order",
    "graspnet_to_poses",
    "gripper_boxes",
    "load_input",
    "object_points_from_depth",
    "poses_to_graspnet",
    "pregrasp_poses",
    "prepare_points",
    "reachability_filter",
    "read_intrinsics",
    "read_pcd",
    "read_point_cloud",
    "read_results",
    "remove_radius_outliers",
    "score_filter",
    "select_grasps",
    "top_k",
    "uncenter_poses",
    "write_depth_png",
    "write_pcd",
    "write_point_cloud",
    "write_results",
]
