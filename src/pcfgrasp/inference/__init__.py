"""The grasp planners and what surrounds them: pre-processing, filters, selection, file formats.

- :mod:`pcfgrasp.inference.planner`     :class:`~pcfgrasp.inference.planner.GraspPlanner`, the PCF-Grasp
  planner around one loaded network, and :func:`~pcfgrasp.inference.planner.load_planner`
- :mod:`pcfgrasp.inference.config`      :class:`~pcfgrasp.inference.config.PlannerConfig`
- :mod:`pcfgrasp.inference.result`      :class:`~pcfgrasp.inference.result.PlanResult` and the
  :class:`~pcfgrasp.inference.result.Planner` protocol every planner implements
- :mod:`pcfgrasp.inference.baseline`    :class:`~pcfgrasp.inference.baseline.AntipodalPlanner`, the
  geometric baseline planner; its candidates come from :mod:`pcfgrasp.inference.geometric`
- :mod:`pcfgrasp.inference.preprocess`  depth -> object points -> 1024 centred FPS points
- :mod:`pcfgrasp.inference.filters`     the paper's score filter; Panda reachability, collision and
  closing checks
- :mod:`pcfgrasp.inference.select`      top-k and Contact-GraspNet's spread-out top-k
- :mod:`pcfgrasp.inference.readers`, :mod:`pcfgrasp.inference.writers`, :mod:`pcfgrasp.inference.graspnet`
  input and result files (npz/npy, depth PNG, PLY/PCD/XYZ; JSON, NPZ, GraspNet-API array)
- :mod:`pcfgrasp.inference.demo`, :mod:`pcfgrasp.inference.cli`  ``pcfgrasp demo`` and ``pcfgrasp predict``

Import the modules directly; this package imports nothing itself.

Frames: the network works in the mean-centred camera frame; everything here takes camera-frame
(un-centred) poses unless it says otherwise. Units are metres and radians.
"""
