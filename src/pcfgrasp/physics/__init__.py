"""Rigid-body physics for grasp labels: a free-floating Panda hand, object bodies and the shake test.

Below :mod:`pcfgrasp.data` (whose labeller calls it); it knows nothing of data sets, networks or robots.

- :mod:`pcfgrasp.physics.hand`    :class:`~pcfgrasp.physics.hand.PandaHand`, the hand (and fingers) of
  PyBullet's Franka Panda model as its own multibody, driven kinematically by a fixed constraint
- :mod:`pcfgrasp.physics.shapes`  collision shapes: thin convex surface plates, V-HACD decompositions
- :mod:`pcfgrasp.physics.bodies`  rigid bodies of meshes (mass, inertia, compound collision shapes)
- :mod:`pcfgrasp.physics.shake`   :class:`~pcfgrasp.physics.shake.ShakeTestConfig`,
  :class:`~pcfgrasp.physics.shake.GraspSimulator` and :func:`~pcfgrasp.physics.shake.check_grasps`
  (close, lift and shake; success and object motion per grasp)

Every function takes or creates an explicit PyBullet client (``pybullet_utils.bullet_client``); nothing
uses PyBullet's implicit default client.
"""
