"""The PCF-Grasp networks: completion (PCN, FoldingNet), PCF-Layer, PointNet++ grasp network.

- :mod:`~pcfgrasp.models.config`: typed, validated configs (``GraspNetConfig.preset("compact" | "paper",
  variant)``), dict / JSON / YAML round trip.
- :mod:`~pcfgrasp.models.build`: :func:`build_model` (the single constructor), :func:`save_model`,
  :func:`load_model` (safetensors + JSON config; nothing is unpickled).
- :mod:`~pcfgrasp.models.grasp_net`: :class:`GraspNet` and its :class:`GraspNetOutput`.
- :mod:`~pcfgrasp.models.completion`, :mod:`~pcfgrasp.models.pcf_layer`,
  :mod:`~pcfgrasp.models.pointnet2`: the building blocks (channels-last).
- :mod:`~pcfgrasp.models.fast`: :func:`prepare_for_inference` (BatchNorm folding, first layer before
  grouping) and bf16 autocast.
- :mod:`~pcfgrasp.models.pretrained`: where trained networks live: the shipped-weights registry
  (:func:`~pcfgrasp.models.pretrained.load_pretrained`), training-checkpoint layout and resolution.
"""

from pcfgrasp.models.build import build_model, load_model, read_config, save_model
from pcfgrasp.models.completion import PCN, CompletionNet, FoldingNet
from pcfgrasp.models.config import (
    COMPLETION_BACKENDS,
    DEFAULT_SIZE,
    VARIANTS,
    CompletionConfig,
    GraspNetConfig,
    PCFLayerConfig,
    SetAbstractionConfig,
)
from pcfgrasp.models.fast import (
    autocast_context,
    bf16_supported,
    compile_available,
    is_prepared,
    prepare_for_inference,
)
from pcfgrasp.models.grasp_net import GraspNet, GraspNetOutput, decode_grasps
from pcfgrasp.models.pcf_layer import PCFLayer

__all__ = [
    "COMPLETION_BACKENDS",
    "DEFAULT_SIZE",
    "PCN",
    "VARIANTS",
    "CompletionConfig",
    "CompletionNet",
    "FoldingNet",
    "GraspNet",
    "GraspNetConfig",
    "GraspNetOutput",
    "PCFLayer",
    "PCFLayerConfig",
    "SetAbstractionConfig",
    "autocast_context",
    "bf16_supported",
    "build_model",
    "compile_available",
    "decode_grasps",
    "is_prepared",
    "load_model",
    "prepare_for_inference",
    "read_config",
    "save_model",
]
