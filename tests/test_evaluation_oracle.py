"""The oracle method: a box whose label grasps are known, in the simulated robot cell."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pcfgrasp.data.objects import ObjectSpec
from pcfgrasp.evaluation.cell import CellConfig, RobotCell
from pcfgrasp.evaluation.oracle import OraclePlanner
from pcfgrasp.geometry.grasp import GRIPPER_DEPTH
from pcfgrasp.observation import Observation


@pytest.mark.slow
def test_oracle_grasps_a_box_across_its_narrow_faces() -> None:
    box = trimesh.creation.box((0.03, 0.03, 0.06))  # resting on any face, a 3 cm extent is horizontal
    spec = ObjectSpec(name="box_test", category="box", source="procedural", mesh=box, density=150.0,
                      friction=1.0)
    with RobotCell(CellConfig(noise="none", open_fully=True), seed=0) as cell:
        oid = cell.add_object(spec, xy=(0.5, 0.0), yaw=0.0)
        cell.settle()
        obs = cell.observe(seed=0).replace(segment_id=oid)
        mesh = cell.objects[oid].world_mesh(cell.client)
        oracle = OraclePlanner(mesh, seed=0)
        res = oracle.plan(obs, max_grasps=10)
        oracle.close()
        assert 0 < len(res) <= 10 and res.info["method"] == "oracle"
        assert np.all(np.diff(res.final_scores) <= 0)  # best first
        # every grasp closes across two parallel faces 3 or 6 cm apart (at most atan(0.5), the candidate
        # sampler's friction cone, off their normal), with the pad centres inside the box
        cone = 1 / np.cos(np.arctan(0.5))
        across = [(res.widths >= d - 1e-3) & (res.widths <= d * cone + 1e-3) for d in (0.03, 0.06)]
        assert np.all(across[0] | across[1])
        pads = res.poses_robot[:, :3, 3] + GRIPPER_DEPTH * res.poses_robot[:, :3, 2]
        lo, hi = mesh.bounds
        assert np.all((pads >= lo - 1e-3) & (pads <= hi + 1e-3))
        assert np.allclose(res.poses_robot, obs.T_robot_camera @ res.poses)
        ex = cell.execute(res.poses_robot[0], float(res.openings[0]), oid)
        assert ex.outcome == "success", ex.detail


def test_oracle_input_errors() -> None:
    box = trimesh.creation.box((0.03, 0.03, 0.03))
    with pytest.raises(ValueError, match=r"^mesh_robot:"):
        OraclePlanner("box")
    with pytest.raises(ValueError, match=r"^opening:"):
        OraclePlanner(box, opening="half")
    with pytest.raises(ValueError, match=r"^T_robot_camera:"):
        OraclePlanner(box).plan(Observation(points=np.zeros((10, 3))))
    with pytest.raises(ValueError, match=r"^observation:"):
        OraclePlanner(box).plan(np.zeros((10, 3)))
