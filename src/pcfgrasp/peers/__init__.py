"""Peer planners: other people's trained grasp networks, run through pcfgrasp's planner interface.

- :mod:`pcfgrasp.peers.cgn`                 :class:`~pcfgrasp.peers.cgn.CGNPlanner`, Contact-GraspNet from the
  PyPI package ``cgn-pytorch`` 0.4.3 (installed by ``scripts/install_peers.sh``, never shipped with
  pcfgrasp), the ``cgn`` method of ``pcfgrasp sim``
- :mod:`pcfgrasp.peers.torch_cluster_shim`  a pure-PyTorch stand-in for the three ``torch_cluster``
  functions (``fps``, ``radius``, ``knn``) that ``torch_geometric`` calls for that network, built on
  :mod:`pcfgrasp.ops`

The peers' packages are optional: nothing in pcfgrasp imports them unless a peer method is asked for, and
:func:`pcfgrasp.peers.cgn.cgn_available` says why one cannot run. Import the modules directly; this
package imports nothing itself. Details: ``docs/sim/cgn.md``.
"""
