"""Training: per-point grasp labels, the Contact-GraspNet losses, data loading and the training loops.

Above :mod:`pcfgrasp.data` and :mod:`pcfgrasp.models`; independent of :mod:`pcfgrasp.inference`. The
package namespace holds the labels and losses; import the rest from its modules:
:mod:`~pcfgrasp.training.config` (:class:`TrainConfig`), :mod:`~pcfgrasp.training.dataset`,
:mod:`~pcfgrasp.training.augment`, :mod:`~pcfgrasp.training.trainer`, :mod:`~pcfgrasp.training.checkpoint`,
:mod:`~pcfgrasp.training.distributed`, :mod:`~pcfgrasp.training.metrics`,
:mod:`~pcfgrasp.training.evaluate` and :mod:`~pcfgrasp.training.cli` (``pcfgrasp train ...``).

- :mod:`~pcfgrasp.training.labels`: :func:`expand_contact_pairs`, :func:`point_labels` (positive mask,
  baseline, approach, width bins from an object's grasp contacts).
- :mod:`~pcfgrasp.training.losses`: :class:`LossConfig`, :func:`grasp_losses` (score, width, ADD-S,
  baseline, approach; separately and in total).
"""

from pcfgrasp.training.labels import (
    DEFAULT_LABEL_RADIUS,
    ContactSet,
    PointLabels,
    expand_contact_pairs,
    point_labels,
)
from pcfgrasp.training.losses import LOSS_NAMES, LossConfig, grasp_losses, label_poses

__all__ = [
    "DEFAULT_LABEL_RADIUS",
    "LOSS_NAMES",
    "ContactSet",
    "LossConfig",
    "PointLabels",
    "expand_contact_pairs",
    "grasp_losses",
    "label_poses",
    "point_labels",
]
