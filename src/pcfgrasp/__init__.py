"""pcfgrasp: PCF-Grasp single-view 6-DoF grasp planning for the Franka Panda, in pure PyTorch.

The names a user needs first are importable from here (loaded on first use, so ``import pcfgrasp`` stays
cheap)::

    from pcfgrasp import GraspPlanner, Observation, PlannerConfig, PlanResult

    planner = GraspPlanner.from_pretrained("default")
    result = planner.plan(Observation(depth=depth, K=K, mask=mask, T_robot_camera=T_robot_camera))

The package is layered; each layer imports only the layers below it (``docs/architecture.md``):

- :mod:`pcfgrasp.cli`: the command line
- :mod:`pcfgrasp.bench`: the benchmarks; :mod:`pcfgrasp.evaluation`: the simulated robot cell, the paper's
  experiments, labeller studies; :mod:`pcfgrasp.service`: ``pcfgrasp serve``, the planner over HTTP
- :mod:`pcfgrasp.inference`: the planners (network and geometric baseline), filters, file formats;
  :mod:`pcfgrasp.training`: labels, losses, data loading and the training loops; :mod:`pcfgrasp.client`:
  the service's client (no torch)
- :mod:`pcfgrasp.data`: training data from meshes; :mod:`pcfgrasp.models`: the networks and their weights
- :mod:`pcfgrasp.physics`: the free Panda hand, rigid bodies and the shake test that labels grasps
- :mod:`pcfgrasp.arm`, :mod:`pcfgrasp.observation`, :mod:`pcfgrasp.visualization`: the Panda arm's IK, the
  planners' input record, pictures
- :mod:`pcfgrasp.gripper`, :mod:`pcfgrasp.camera`, :mod:`pcfgrasp.geometry`, :mod:`pcfgrasp.ops`: the
  Panda hand, pinhole cameras, rigid transforms and grasps, point-cloud operators
- :mod:`pcfgrasp.validation`, :mod:`pcfgrasp.errors`: argument checks and exceptions
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

from pcfgrasp._version import __version__

if TYPE_CHECKING:  # pragma: no cover
    from pcfgrasp.inference.config import PlannerConfig
    from pcfgrasp.inference.planner import GraspPlanner
    from pcfgrasp.inference.result import PlanResult
    from pcfgrasp.observation import Observation

#: Lazily exported name -> the module that defines it.
_EXPORTS: dict[str, str] = {
    "GraspPlanner": "pcfgrasp.inference.planner",
    "PlannerConfig": "pcfgrasp.inference.config",
    "PlanResult": "pcfgrasp.inference.result",
    "Observation": "pcfgrasp.observation",
}

__all__ = ["GraspPlanner", "Observation", "PlanResult", "PlannerConfig", "__version__"]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'pcfgrasp' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
