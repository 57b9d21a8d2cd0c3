"""Writers of planner results (JSON, NPZ, GraspNet-API array), depth images and point clouds.

Results (:func:`write_results`): a JSON file (the document of :func:`grasps_document`, which the grasp
service also answers with), an NPZ file and a GraspNet-API ``GraspGroup`` array
(:func:`pcfgrasp.inference.graspnet.poses_to_graspnet`); :func:`pcfgrasp.inference.readers.read_results`
reads them back. Frames: ``camera`` is the OpenCV camera frame of the input (x right, y down, z forward),
``robot`` the robot base frame; gripper frame ACRONYM (origin at the hand base, +z approach, +x closing).
With a robot frame the results also hold what a Franka controller commands: each grasp's tool centre point
(``panda_hand_tcp``, :func:`pcfgrasp.gripper.tcp_poses`) and the TCP at the pre-grasp, ``pregrasp_offset``
back along the approach (:func:`pcfgrasp.arm.pregrasp_poses`), both in the robot base frame.
Units: metres.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pcfgrasp.arm import pregrasp_poses
from pcfgrasp.geometry.grasp import GRIPPER_DEPTH, opening_from_width
from pcfgrasp.geometry.transforms import matrix_to_quaternion
from pcfgrasp.gripper import tcp_poses
from pcfgrasp.inference.graspnet import GRASPNET_DEPTH, poses_to_graspnet
from pcfgrasp.validation import check_number

__all__ = ["grasps_document", "write_depth_png", "write_pcd", "write_point_cloud", "write_results"]

PathLike = str | Path

#: The pre-grasp distance of results written without one, metres (the planner's default
#: ``PlannerConfig.pregrasp_offset``).
DEFAULT_PREGRASP_OFFSET = 0.1


def _points_array(points: object, name: str) -> np.ndarray:
    arr = np.asarray(points)
    if arr.dtype.kind not in "fiu" or arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected a numeric (N, 3) array, got shape {arr.shape} dtype {arr.dtype}")
    return arr.astype(np.float64)


def write_depth_png(path: PathLike, depth_m: np.ndarray) -> Path:
    """Write a depth image in metres as a 16-bit PNG in millimetres (0 = invalid; NaN/inf -> 0).

    Args:
        path: output file.
        depth_m: (H, W) depth in metres, at most 65.535 m.

    Returns:
        The path written.
    """
    from PIL import Image

    d = np.asarray(depth_m, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"depth_m: expected an (H, W) image, got shape {d.shape}")
    mm = np.where(np.isfinite(d) & (d > 0), np.round(d * 1000.0), 0.0)
    if mm.max(initial=0) > 65535:
        raise ValueError("depth_m: depth above 65.535 m does not fit a 16-bit PNG in millimetres")
    p = Path(path)
    Image.fromarray(mm.astype(np.uint16)).save(p)
    return p


def write_pcd(path: PathLike, points: np.ndarray, binary: bool = True) -> Path:
    """Write (N, 3) points as a PCD v0.7 file (float32 x y z, ``DATA binary`` or ``ascii``)."""
    pts = _points_array(points, "points")
    n = len(pts)
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
        f"COUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n"
        f"DATA {'binary' if binary else 'ascii'}\n"
    )
    p = Path(path)
    with open(p, "wb") as f:
        f.write(header.encode("ascii"))
        if binary:
            f.write(pts.astype("<f4").tobytes())
        else:
            np.savetxt(f, pts.astype(np.float32), fmt="%.9g")
    return p


def write_point_cloud(path: PathLike, points: np.ndarray, binary: bool = True) -> Path:
    """Write (N, 3) points as ``.ply`` (trimesh), ``.pcd``, ``.xyz`` / ``.txt`` or ``.npy`` by suffix."""
    pts = _points_array(points, "points")
    p = Path(path)
    ext = p.suffix.lower()
    if ext == ".pcd":
        return write_pcd(p, pts, binary)
    if ext == ".ply":
        import trimesh

        trimesh.PointCloud(pts).export(p, encoding="binary" if binary else "ascii")
    elif ext in (".xyz", ".txt"):
        np.savetxt(p, pts, fmt="%.9g")
    elif ext == ".npy":
        np.save(p, pts)
    else:
        raise ValueError(f"path: unknown point cloud format {ext!r} (expected .ply, .pcd, .xyz, .txt, .npy)")
    return p


# ------------------------------------------------------------------------------------------------ output


def _pose_entry(T: np.ndarray) -> dict[str, Any]:
    return {
        "pose": T.tolist(),
        "position": T[:3, 3].tolist(),
        "quaternion_xyzw": np.asarray(matrix_to_quaternion(T[:3, :3])).tolist(),
    }


def _result_arrays(
    poses: np.ndarray,
    scores: np.ndarray,
    widths: np.ndarray,
    final_scores: np.ndarray | None,
    contacts: np.ndarray | None,
    T_robot_camera: np.ndarray | None,
    object_id: int | np.ndarray,
    openings: object,
    pregrasp_offset: float = DEFAULT_PREGRASP_OFFSET,
) -> dict[str, Any]:
    """The validated float64 / int64 arrays of :func:`write_results` (see its Args), shared by the writers."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses: expected shape (M, 4, 4), got {poses.shape}")
    m = len(poses)

    def vec(x: object, nm: str, shape: tuple[int, ...]) -> np.ndarray:
        arr = np.asarray(x, dtype=np.float64)
        if arr.shape != shape:
            raise ValueError(f"{nm}: expected shape {shape}, got {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError(f"{nm}: contains NaN or inf")
        return arr

    if not np.isfinite(poses).all():
        raise ValueError("poses: contains NaN or inf")
    s = vec(scores, "scores", (m,))
    w = vec(widths, "widths", (m,))
    fs = s if final_scores is None else vec(final_scores, "final_scores", (m,))
    c = None if contacts is None else vec(contacts, "contacts", (m, 3))
    T = None if T_robot_camera is None else vec(T_robot_camera, "T_robot_camera", (4, 4))
    if openings is None:
        op = np.asarray(opening_from_width(w), dtype=np.float64)
    else:
        op = vec(openings, "openings", (m,))
    ids = np.asarray(object_id)
    if ids.dtype.kind not in "iu" or ids.shape not in ((), (m,)):
        raise ValueError(f"object_id: expected an integer or ({m},) integers, got {ids!r}")
    ids = np.broadcast_to(ids.astype(np.int64), (m,))
    off = check_number(pregrasp_offset, "pregrasp_offset", 0.0, what="a distance >= 0 in metres")
    robot = None if T is None else T @ poses
    tcp = None if robot is None else tcp_poses(robot)
    pre = None if robot is None else tcp_poses(pregrasp_poses(robot, off))
    return {
        "poses": poses, "scores": s, "widths": w, "final_scores": fs, "contacts": c, "T": T,
        "openings": op, "ids": ids, "with_ids": bool(m and (ids >= 0).any()),
        "poses_robot": robot, "pregrasp_offset": off,
        "tcp_robot": tcp, "pregrasp_tcp_robot": pre,
    }


def _document(a: Mapping[str, Any], meta: Mapping[str, Any]) -> dict[str, Any]:
    """The JSON document of the arrays of :func:`_result_arrays` (layout: :func:`grasps_document`)."""
    poses, poses_robot, c, ids = a["poses"], a["poses_robot"], a["contacts"], a["ids"]
    grasps = []
    for i in range(len(poses)):
        g: dict[str, Any] = {
            "rank": i,
            "score": float(a["scores"][i]),
            "final_score": float(a["final_scores"][i]),
            "width": float(a["widths"][i]),
            "opening": float(a["openings"][i]),
            "camera": _pose_entry(poses[i]),
        }
        if a["with_ids"]:
            g["object_id"] = int(ids[i])
        if c is not None:
            g["contact"] = c[i].tolist()
        if poses_robot is not None:
            g["robot"] = _pose_entry(poses_robot[i])
            g["robot_tcp"] = _pose_entry(a["tcp_robot"][i])
            g["robot_pregrasp_tcp"] = _pose_entry(a["pregrasp_tcp_robot"][i])
        grasps.append(g)
    doc: dict[str, Any] = {
        "format": "pcfgrasp-grasps",
        "version": 1,
        "units": "metres",
        "frames": {
            "camera": "OpenCV camera frame of the input (x right, y down, z forward)",
            "robot": "robot base frame (only with T_robot_camera)",
            "gripper": "ACRONYM Panda: origin at the hand base, +z approach, +x closing; "
            f"finger pads at z = {GRIPPER_DEPTH}",
            "tcp": f"Franka Hand TCP (panda_hand_tcp): panda_hand moved {GRIPPER_DEPTH} m along its z, the "
            "point between the finger pads; fingers close along its y (robot_tcp, robot_pregrasp_tcp)",
        },
        "quaternion_order": "xyzw",
        "T_robot_camera": None if a["T"] is None else a["T"].tolist(),
        "pregrasp_offset": a["pregrasp_offset"],
        "metadata": dict(meta),
        "grasps": grasps,
    }
    if a["with_ids"]:
        first: dict[int, list[int]] = {}
        for i, o in enumerate(ids.tolist()):
            first.setdefault(o, [i, 0])[1] += 1
        doc["objects"] = {str(o): {"first": f, "count": n} for o, (f, n) in first.items()}
    return doc


def grasps_document(
    poses: np.ndarray,
    scores: np.ndarray,
    widths: np.ndarray,
    *,
    final_scores: np.ndarray | None = None,
    contacts: np.ndarray | None = None,
    T_robot_camera: np.ndarray | None = None,
    object_id: int | np.ndarray = -1,
    metadata: Mapping[str, Any] | None = None,
    openings: object = None,
    pregrasp_offset: float = DEFAULT_PREGRASP_OFFSET,
) -> dict[str, Any]:
    """The JSON document that :func:`write_results` writes as ``<name>.json``, as a dict.

    Layout: ``format`` ("pcfgrasp-grasps"), ``version`` (1), ``units``, ``frames``, ``quaternion_order``
    ("xyzw"), ``T_robot_camera`` ((4, 4) nested lists or ``None``), ``pregrasp_offset`` (metres),
    ``metadata`` and ``grasps``, one entry per
    grasp in rank order with ``rank``, ``score``, ``final_score``, ``width`` and ``opening`` (metres),
    ``camera`` (``pose`` 4x4, ``position`` (3,), ``quaternion_xyzw`` (4,)), and where they apply ``contact``
    (camera frame), ``robot`` (the same pose entry in the robot base frame), ``robot_tcp`` and
    ``robot_pregrasp_tcp`` (the Franka TCP at the grasp and at the pre-grasp, robot base frame) and
    ``object_id``; scene results
    add ``objects`` (``{id: {"first": i, "count": n}}``). Every value is a plain JSON number, string, list or
    dict (no NaN: non-finite arrays are refused).

    Args:
        poses, scores, widths, final_scores, contacts, T_robot_camera, object_id, metadata, openings,
            pregrasp_offset: as :func:`write_results`.

    Returns:
        The document (``json.dumps(doc, allow_nan=False)`` serialises it).
    """
    a = _result_arrays(poses, scores, widths, final_scores, contacts, T_robot_camera, object_id, openings,
                       pregrasp_offset)
    return _document(a, metadata or {})


def write_results(
    out_dir: PathLike,
    poses: np.ndarray,
    scores: np.ndarray,
    widths: np.ndarray,
    *,
    final_scores: np.ndarray | None = None,
    contacts: np.ndarray | None = None,
    T_robot_camera: np.ndarray | None = None,
    object_id: int | np.ndarray = -1,
    name: str = "grasps",
    formats: Sequence[str] = ("json", "npz", "graspnet"),
    metadata: Mapping[str, Any] | None = None,
    graspnet_depth: float = GRASPNET_DEPTH,
    openings: object = None,
    pregrasp_offset: float = DEFAULT_PREGRASP_OFFSET,
) -> dict[str, Path]:
    """Write planned grasps as JSON, NPZ and/or a GraspNet-API array.

    Args:
        out_dir: output folder (created if missing).
        poses: (M, 4, 4) gripper poses in the camera frame (un-centred), metres, rank order.
        scores: (M,) network scores.
        widths: (M,) predicted contact widths in metres; the commanded opening is
            ``min(width + 0.005, 0.08)``.
        final_scores: (M,) scores after the score filter (default: ``scores``).
        contacts: (M, 3) contact points in the camera frame.
        T_robot_camera: (4, 4) camera pose in the robot base frame; adds robot-frame poses.
        object_id: the target's id (an int for every grasp, or (M,) ints for a whole scene's grasps, grouped
            by object): the GraspNet array's object-id column; ids >= 0 are also written per grasp
            (``object_id``) and as an ``objects`` index (``{id: {"first": i, "count": n}}``) in the JSON,
            and as ``object_ids`` in the NPZ.
        name: file name stem: ``<name>.json``, ``<name>.npz``, ``<name>_graspnet.npy``.
        formats: any of ``"json"``, ``"npz"``, ``"graspnet"``.
        metadata: extra JSON-serialisable information stored in the JSON and NPZ files.
        graspnet_depth: the GraspNet depth of :func:`poses_to_graspnet`.
        openings: (M,) commanded finger openings in metres, written as each grasp's ``opening`` (and the
            GraspNet width); default ``min(width + 0.005, 0.08)`` from ``widths``.
            :meth:`PlanResult.save <pcfgrasp.inference.result.PlanResult.save>` passes the planner's own.
        pregrasp_offset: with ``T_robot_camera``, the pre-grasp TCP poses lie this many metres back along
            each grasp's approach (default 0.1; ``PlanResult.save`` passes the planner's
            ``pregrasp_offset``).

    Returns:
        ``{format: path}`` of the files written. The JSON file is :func:`grasps_document`'s document.
    """
    a = _result_arrays(poses, scores, widths, final_scores, contacts, T_robot_camera, object_id, openings,
                       pregrasp_offset)
    unknown = set(formats) - {"json", "npz", "graspnet"}
    if unknown:
        raise ValueError(f"formats: unknown {sorted(unknown)} (expected json, npz, graspnet)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    meta = dict(metadata or {})

    if "json" in formats:
        path = out / f"{name}.json"
        path.write_text(json.dumps(_document(a, meta), indent=1, allow_nan=False))
        written["json"] = path
    if "npz" in formats:
        arrays: dict[str, np.ndarray] = {
            "poses_camera": a["poses"],
            "scores": a["scores"],
            "final_scores": a["final_scores"],
            "widths": a["widths"],
            "openings": a["openings"],
            "metadata_json": np.array(json.dumps(meta)),
        }
        if a["with_ids"]:
            arrays["object_ids"] = np.array(a["ids"])
        if a["contacts"] is not None:
            arrays["contacts"] = a["contacts"]
        if a["T"] is not None:
            arrays["T_robot_camera"] = a["T"]
            arrays["poses_robot"] = a["poses_robot"]
            arrays["tcp_robot"] = a["tcp_robot"]
            arrays["pregrasp_tcp_robot"] = a["pregrasp_tcp_robot"]
            arrays["pregrasp_offset"] = np.array(a["pregrasp_offset"])
        path = out / f"{name}.npz"
        np.savez(path, **arrays)
        written["npz"] = path
    if "graspnet" in formats:
        path = out / f"{name}_graspnet.npy"
        np.save(path, poses_to_graspnet(a["poses"], a["openings"], a["final_scores"], depth=graspnet_depth,
                                        object_ids=a["ids"]))
        written["graspnet"] = path
    return written
