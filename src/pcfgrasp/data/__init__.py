"""Training data from meshes: objects, splits, rendering, noise, views and grasp labels.

Above :mod:`pcfgrasp.physics` (the labeller's shake test), below the planners and the training loops.

Modules (import them directly; this package imports nothing heavy):

- :mod:`pcfgrasp.data.meshing`    closed-form mesh primitives (revolutions, lofts, boxes, extrusions, SDFs)
- :mod:`pcfgrasp.data.objects`    :class:`ObjectSpec` and the procedural household-object library
- :mod:`pcfgrasp.data.sources`    meshes from pybullet_data, folders of mesh files and ACRONYM files
- :mod:`pcfgrasp.data.splits`     deterministic train / val / test splits with unseen test categories
- :mod:`pcfgrasp.data.render`     depth and segmentation rendering by ray casting (embree)
- :mod:`pcfgrasp.data.noise`      depth noise models
- :mod:`pcfgrasp.data.scenes`     an object on a table, camera views and per-view training records
- :mod:`pcfgrasp.data.acronym`    ACRONYM HDF5 grasp files (read and write)
- :mod:`pcfgrasp.data.antipodal`, :mod:`pcfgrasp.data.contacts`, :mod:`pcfgrasp.data.collision`
  grasp sampling and labelling
"""
