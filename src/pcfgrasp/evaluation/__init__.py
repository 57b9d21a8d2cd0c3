"""Evaluation on top of the planners: the simulated robot cell, the paper's experiments, labeller studies.

- :mod:`pcfgrasp.evaluation.cell`         the robot cell: Panda arm, table, D435 camera in three
  placements, grasp execution with failure causes
- :mod:`pcfgrasp.evaluation.experiments`  the paper's experiments (Table I, Table III, cameras, clutter)
  as resumable trial records, summaries, tables and charts
- :mod:`pcfgrasp.evaluation.cli`          ``pcfgrasp sim ...``
- :mod:`pcfgrasp.evaluation.labeller_agreement`  the physics labeller against real ACRONYM labels
"""
