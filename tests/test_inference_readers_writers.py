"""Round-trip and error tests of pcfgrasp.inference.readers and pcfgrasp.inference.writers."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from pcfgrasp.camera import REALSENSE_D435
from pcfgrasp.errors import InputError
from pcfgrasp.geometry.grasp import grasp_poses, opening_from_width
from pcfgrasp.geometry.transforms import make_transform, quaternion_to_matrix, random_rotation
from pcfgrasp.gripper import PANDA
from pcfgrasp.inference.graspnet import GRASPNET_DEPTH, graspnet_to_poses, poses_to_graspnet
from pcfgrasp.inference.preprocess import PreprocessConfig
from pcfgrasp.inference.readers import load_input, read_intrinsics, read_pcd, read_point_cloud, read_results
from pcfgrasp.inference.writers import write_depth_png, write_point_cloud, write_results

K = REALSENSE_D435.K


def _scene(h=480, w=640):
    v, u = np.mgrid[:h, :w]
    seg = np.zeros((h, w), np.uint8)
    seg[(u - 320) ** 2 + (v - 240) ** 2 < 50**2] = 3
    seg[:40, :40] = 7
    depth = np.where(seg == 3, 0.6, 1.2).astype(np.float32)
    depth[:5] = 0.0  # some invalid rows
    rgb = np.zeros((h, w, 3), np.uint8)
    return depth, seg, rgb


def _cloud(n=200, seed=0):
    return np.random.default_rng(seed).uniform(-0.1, 0.1, (n, 3)) + np.array([0.0, 0.0, 0.7])


# ----------------------------------------------------------------------------------- dict-style inputs


def test_npz_round_trip_with_segment_id(tmp_path):
    depth, seg, rgb = _scene()
    path = tmp_path / "scene.npz"
    np.savez(path, depth=depth, K=K, segmap=seg, rgb=rgb)
    data = load_input(path, segment_id=3)
    assert data.kind == "depth"
    np.testing.assert_array_equal(data.depth, depth)
    np.testing.assert_array_equal(data.K, K)
    np.testing.assert_array_equal(data.mask, seg == 3)
    assert data.rgb.shape == (480, 640, 3)
    pts = data.object_points()
    assert len(pts) == int((seg == 3).sum()) and np.allclose(pts[:, 2], 0.6)
    with pytest.raises(ValueError, match="segment_id"):
        load_input(path)  # two labels: ambiguous
    with pytest.raises(ValueError, match="segment_id"):
        load_input(path, segment_id=5)


def test_pickled_npy_dict_contact_graspnet_layout(tmp_path):
    depth, seg, rgb = _scene()
    seg[seg == 7] = 0  # a single object: used without segment_id
    path = tmp_path / "scene.npy"
    np.save(path, {"depth": depth, "K": K.reshape(9), "seg": seg, "rgb": rgb}, allow_pickle=True)
    data = load_input(path)
    np.testing.assert_array_equal(data.mask, seg == 3)
    np.testing.assert_allclose(data.K, K)
    with pytest.raises(ValueError, match="allow_pickle"):
        load_input(path, allow_pickle=False)


def test_npy_arrays_cloud_and_depth(tmp_path):
    pts = _cloud()
    np.save(tmp_path / "cloud.npy", pts)
    data = load_input(tmp_path / "cloud.npy")
    assert data.kind == "points"
    np.testing.assert_allclose(data.points, pts)
    depth, seg, _ = _scene()
    np.save(tmp_path / "depth.npy", depth)
    with pytest.raises(ValueError, match="intrinsics"):
        load_input(tmp_path / "depth.npy")
    d = load_input(tmp_path / "depth.npy", intrinsics=REALSENSE_D435, mask=seg == 3)
    np.testing.assert_array_equal(d.K, K)


def test_npz_point_cloud_entry(tmp_path):
    pts = _cloud()
    np.savez(tmp_path / "pc.npz", xyz=pts)
    np.testing.assert_allclose(load_input(tmp_path / "pc.npz").points, pts)


# ---------------------------------------------------------------------------------- depth PNG inputs


@pytest.mark.parametrize("fmt", ["json", "yaml", "yaml_K"])
def test_depth_png_with_intrinsics_and_mask(tmp_path, fmt):
    depth, seg, _ = _scene()
    write_depth_png(tmp_path / "depth.png", depth)
    from PIL import Image

    Image.fromarray(((seg == 3) * 255).astype(np.uint8)).save(tmp_path / "mask.png")
    if fmt == "json":
        intr = tmp_path / "cam.json"
        intr.write_text(json.dumps(REALSENSE_D435.to_dict()))
    elif fmt == "yaml":
        intr = tmp_path / "cam.yaml"
        intr.write_text(
            yaml.safe_dump({"fx": 616.36529541, "fy": 616.20294189, "cx": 310.25881958, "cy": 236.59980774})
        )
    else:
        intr = tmp_path / "cam.yml"
        intr.write_text(yaml.safe_dump({"K": K.tolist(), "width": 640, "height": 480}))
    data = load_input(tmp_path / "depth.png", depth_scale=0.001, mask=tmp_path / "mask.png", intrinsics=intr)
    np.testing.assert_allclose(data.depth, np.where(depth > 0, depth, 0), atol=5e-4)  # mm rounding
    np.testing.assert_array_equal(data.mask, seg == 3)
    np.testing.assert_allclose(data.K, K)
    # a label PNG with segment_id
    Image.fromarray(seg).save(tmp_path / "labels.png")
    d2 = load_input(tmp_path / "depth.png", depth_scale=0.001, mask=tmp_path / "labels.png", segment_id=7,
                    intrinsics=intr)
    np.testing.assert_array_equal(d2.mask, seg == 7)


def test_depth_png_errors(tmp_path):
    depth, seg, _ = _scene()
    write_depth_png(tmp_path / "depth.png", depth)
    with pytest.raises(ValueError, match="intrinsics"):
        load_input(tmp_path / "depth.png", depth_scale=0.001)
    with pytest.raises(ValueError, match="mask"):
        load_input(tmp_path / "depth.png", depth_scale=0.001, mask=(seg == 3)[:-1], intrinsics=K)
    with pytest.raises(ValueError, match="mask: the mask is empty"):
        load_input(tmp_path / "depth.png", depth_scale=0.001, mask=np.zeros_like(seg), intrinsics=K)
    with pytest.raises(ValueError, match="no valid depth"):
        m = np.zeros(seg.shape, bool)
        m[:5] = True  # rows with invalid depth only
        load_input(tmp_path / "depth.png", depth_scale=0.001, mask=m, intrinsics=K)
    with pytest.raises(ValueError, match="intrinsics"):
        load_input(tmp_path / "depth.png", depth_scale=0.001,
                   intrinsics={"K": K.tolist(), "width": 320, "height": 240})
    with pytest.raises(ValueError, match="intrinsics: expected a 3x3"):
        load_input(tmp_path / "depth.png", depth_scale=0.001, intrinsics=np.eye(4))
    np.savez(tmp_path / "badK.npz", depth=depth, K=np.eye(2))
    with pytest.raises(ValueError, match=r"badK\.npz: K: expected a 3x3"):
        load_input(tmp_path / "badK.npz")
    with pytest.raises(ValueError, match="NaN"):
        load_input(tmp_path / "depth.png", depth_scale=0.001, intrinsics=np.full((3, 3), np.nan))
    write_depth_png(tmp_path / "zeros.png", np.zeros((10, 10)))
    with pytest.raises(ValueError, match="invalid"):
        load_input(tmp_path / "zeros.png", depth_scale=0.001, intrinsics=K)
    from PIL import Image

    Image.fromarray(np.zeros((10, 10, 3), np.uint8)).save(tmp_path / "rgb.png")
    with pytest.raises(ValueError, match="16-bit"):
        load_input(tmp_path / "rgb.png", intrinsics=K)
    with pytest.raises(FileNotFoundError, match="mask"):
        load_input(tmp_path / "depth.png", depth_scale=0.001, mask=tmp_path / "nope.png", intrinsics=K)
    with pytest.raises(FileNotFoundError, match="intrinsics"):
        load_input(tmp_path / "depth.png", depth_scale=0.001, intrinsics=tmp_path / "nope.json")


def test_read_intrinsics_variants(tmp_path):
    K1, size = read_intrinsics(
        {"camera_matrix": {"data": K.reshape(9).tolist()}, "width": 640, "height": 480}
    )
    np.testing.assert_allclose(K1, K)
    assert size == (480, 640)
    assert read_intrinsics(REALSENSE_D435)[1] == (480, 640)
    with pytest.raises(ValueError, match="intrinsics"):
        read_intrinsics({"fx": 1.0})
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"bad\.json"):
        read_intrinsics(tmp_path / "bad.json")


# --------------------------------------------------------------------------------------- point clouds


@pytest.mark.parametrize(
    "suffix, binary",
    [
        (".ply", True),
        (".ply", False),
        (".pcd", True),
        (".pcd", False),
        (".xyz", True),
        (".txt", True),
        (".npy", True),
    ],
)
def test_point_cloud_round_trip(tmp_path, suffix, binary):
    pts = _cloud()
    path = write_point_cloud(tmp_path / f"cloud{suffix}", pts, binary=binary)
    back = read_point_cloud(path)
    atol = 1e-6 if suffix in (".pcd",) else 1e-7  # PCD stores float32
    np.testing.assert_allclose(back, pts, atol=atol)
    data = load_input(path)
    assert data.kind == "points" and data.points.shape == (200, 3)
    assert data.object_points().dtype == np.float64  # as read


def test_pcd_reader_handles_extra_fields_and_counts(tmp_path):
    # a hand-written PCL-style binary file: x y z rgb (packed float) + a 2-count normal field
    n = 4
    rec = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<f4"), ("nn", "<f8", (2,))])
    pts = np.arange(12, dtype=np.float32).reshape(4, 3)
    rec["x"], rec["y"], rec["z"] = pts.T
    header = (
        "VERSION 0.7\nFIELDS x y z rgb nn\nSIZE 4 4 4 4 8\nTYPE F F F F F\nCOUNT 1 1 1 1 2\n"
        f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    )
    (tmp_path / "a.pcd").write_bytes(header.encode() + rec.tobytes())
    np.testing.assert_allclose(read_pcd(tmp_path / "a.pcd"), pts)
    ascii_header = header.replace("DATA binary", "DATA ascii").replace(
        "FIELDS x y z rgb nn", "FIELDS rgb x y z nn"
    )
    rows = "\n".join(f"0 {p[0]} {p[1]} {p[2]} 1 2" for p in pts)
    (tmp_path / "b.pcd").write_text(ascii_header + rows + "\n")
    np.testing.assert_allclose(read_pcd(tmp_path / "b.pcd"), pts)


def test_point_cloud_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"missing\.ply"):
        load_input(tmp_path / "missing.ply")
    (tmp_path / "x.obj2").write_text("hello")
    with pytest.raises(ValueError, match="unknown input format"):
        load_input(tmp_path / "x.obj2")
    pts = _cloud()
    pts[3, 1] = np.nan
    write_point_cloud(tmp_path / "nan.pcd", pts)
    with pytest.raises(ValueError, match="drop_nonfinite"):
        load_input(tmp_path / "nan.pcd")
    assert load_input(tmp_path / "nan.pcd", drop_nonfinite=True).points.shape == (199, 3)
    np.save(tmp_path / "inf.npy", np.where(np.arange(600).reshape(200, 3) == 5, np.inf, 1.0))
    with pytest.raises(ValueError, match="NaN or inf"):
        load_input(tmp_path / "inf.npy")
    (tmp_path / "empty.xyz").write_text("")
    with pytest.raises(ValueError, match="no points"):
        read_point_cloud(tmp_path / "empty.xyz")
    (tmp_path / "two.xyz").write_text("1 2\n3 4\n")
    with pytest.raises(ValueError, match="3 columns"):
        read_point_cloud(tmp_path / "two.xyz")
    (tmp_path / "bad.pcd").write_text(
        "VERSION 0.7\nFIELDS a b c\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        "WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3\n"
    )
    with pytest.raises(ValueError, match="no 'x' field"):
        read_pcd(tmp_path / "bad.pcd")
    (tmp_path / "lzf.pcd").write_text(
        "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 1\nDATA binary_compressed\n"
    )
    with pytest.raises(ValueError, match="binary_compressed"):
        read_pcd(tmp_path / "lzf.pcd")
    (tmp_path / "trunc.pcd").write_bytes(
        b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 10\nDATA binary\n" + b"\0" * 12
    )
    with pytest.raises(ValueError, match="truncated"):
        read_pcd(tmp_path / "trunc.pcd")
    (tmp_path / "garbage.ply").write_bytes(b"\x00\x01garbage")
    with pytest.raises(ValueError, match=r"garbage\.ply"):
        read_point_cloud(tmp_path / "garbage.ply")
    with pytest.raises(ValueError, match="mask"):
        load_input(tmp_path / "nan.pcd", mask=np.ones((2, 2), bool), drop_nonfinite=True)
    with pytest.raises(ValueError, match="unknown point cloud format"):
        write_point_cloud(tmp_path / "c.stl", _cloud())


def test_npz_without_depth_or_points(tmp_path):
    np.savez(tmp_path / "odd.npz", foo=np.zeros(3))
    with pytest.raises(ValueError, match="no 'depth'"):
        load_input(tmp_path / "odd.npz")
    (tmp_path / "corrupt.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"corrupt\.npz"):
        load_input(tmp_path / "corrupt.npz")


# ------------------------------------------------------------------------------ large point clouds


def _subset(n, k, seed=0):
    """The rows the readers (and prepare_points) keep: a sorted seeded random subset of k of n."""
    return np.sort(np.random.default_rng(seed).choice(n, size=k, replace=False))


def test_large_npy_cloud_is_subsampled_to_the_planner_cap(tmp_path):
    cap = PreprocessConfig().max_points
    pts = np.random.default_rng(1).normal(size=(cap + 5000, 3)).astype(np.float32)
    np.save(tmp_path / "big.npy", pts)
    data = load_input(tmp_path / "big.npy")
    assert type(data.points) is np.ndarray  # not a view of the memory-mapped file
    assert data.points.dtype == np.float64 and data.points.flags.c_contiguous
    assert data.points.shape == (cap, 3) and data.n_source_points == cap + 5000
    np.testing.assert_array_equal(data.points, pts[_subset(cap + 5000, cap)])  # the planner's draw
    # another seed, another subset; None keeps everything; exactly the cap: unchanged
    other = load_input(tmp_path / "big.npy", seed=1).points
    assert other.shape == (cap, 3) and not np.array_equal(other, data.points)
    full = load_input(tmp_path / "big.npy", max_points=None)
    np.testing.assert_array_equal(full.points, pts.astype(np.float64))
    assert full.n_source_points == cap + 5000
    np.save(tmp_path / "cap.npy", pts[:cap])
    np.testing.assert_array_equal(load_input(tmp_path / "cap.npy").points, pts[:cap].astype(np.float64))


def test_large_cloud_subsampling_in_every_format(tmp_path):
    pts = np.random.default_rng(2).normal(size=(3000, 3))
    keep = pts[_subset(3000, 500)]
    np.savez(tmp_path / "pc.npz", xyz=pts.reshape(30, 100, 3))
    write_point_cloud(tmp_path / "pc.pcd", pts)
    write_point_cloud(tmp_path / "pc.xyz", pts)
    np.save(tmp_path / "pc6.npy", np.hstack([pts, np.ones((3000, 3))]))  # extra columns (e.g. normals)
    for name in ("pc.npz", "pc.pcd", "pc.xyz"):
        data = load_input(tmp_path / name, max_points=500)
        assert data.points.shape == (500, 3) and data.n_source_points == 3000, name
        np.testing.assert_allclose(data.points, keep, rtol=1e-6, atol=1e-7, err_msg=name)
    np.testing.assert_array_equal(read_point_cloud(tmp_path / "pc6.npy", max_points=500), keep)
    assert read_point_cloud(tmp_path / "pc6.npy").shape == (3000, 3)  # the reader's default: every point
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="max_points"):
            load_input(tmp_path / "pc.npz", max_points=bad)


def test_large_cloud_with_nan_rows(tmp_path):
    pts = np.random.default_rng(3).normal(size=(4000, 3)).astype(np.float32)
    pts[::4, 2] = np.nan
    pts[1, 0] = -np.inf
    np.save(tmp_path / "nan.npy", pts)
    with pytest.raises(InputError, match=r"nan\.npy: 1001 of 4000 points contain NaN or inf"):
        load_input(tmp_path / "nan.npy", max_points=100)
    data = load_input(tmp_path / "nan.npy", max_points=100, drop_nonfinite=True)
    finite = pts[np.isfinite(pts).all(axis=1)]
    assert data.n_source_points == len(finite) == 2999
    np.testing.assert_array_equal(data.points, finite[_subset(len(finite), 100)])  # drawn from finite rows
    assert len(load_input(tmp_path / "nan.npy", max_points=5000, drop_nonfinite=True).points) == 2999
    np.save(tmp_path / "allnan.npy", np.full((10, 3), np.nan))
    with pytest.raises(InputError, match="no \\(finite\\) points"):
        load_input(tmp_path / "allnan.npy", drop_nonfinite=True)


# --------------------------------------------------------------------------- unreadable NumPy files


def _npz_bytes(tmp_path):
    depth, seg, _ = _scene(60, 80)
    np.savez(tmp_path / "good.npz", depth=depth, K=K, segmap=seg)
    return (tmp_path / "good.npz").read_bytes()


def _assert_unreadable(path, what, reason, **kwargs):
    with pytest.raises(InputError) as info:
        load_input(path, **kwargs)
    message = str(info.value)
    assert message.startswith(f"{path}: unreadable file: not a readable NumPy {what} ("), message
    assert reason in message, message
    return message


def test_truncated_npz(tmp_path):
    raw = _npz_bytes(tmp_path)
    for cut in (len(raw) // 2, 10, len(raw) - 1):
        (tmp_path / "cut.npz").write_bytes(raw[:cut])
        _assert_unreadable(tmp_path / "cut.npz", ".npz archive", "truncated or corrupt")
    with pytest.raises(InputError, match=r"cut\.npz: unreadable file: not a readable NumPy \.npz archive"):
        read_results(tmp_path / "cut.npz")
    # corrupt data inside an entry: the entry is named
    bad = bytearray(raw)
    bad[len(bad) // 3] ^= 0xFF
    (tmp_path / "flip.npz").write_bytes(bytes(bad))
    _assert_unreadable(tmp_path / "flip.npz", ".npz archive", "entry 'depth'")


def test_random_bytes(tmp_path):
    junk = np.random.default_rng(0).bytes(4096)
    junk = b"\x11" + junk[1:]  # not a pickle opcode either
    (tmp_path / "junk.npy").write_bytes(junk)
    (tmp_path / "junk.npz").write_bytes(junk)
    for allow_pickle in (True, False):
        msg = _assert_unreadable(tmp_path / "junk.npy", ".npy file", "header", allow_pickle=allow_pickle)
        assert "allow_pickle" not in msg  # not mistaken for a pickled dict
        msg = _assert_unreadable(tmp_path / "junk.npz", ".npz archive", "not NumPy data",
                                 allow_pickle=allow_pickle)
        assert "pickle" not in msg
    with pytest.raises(InputError, match=r"junk\.npy: unreadable file: not a readable NumPy \.npy file"):
        read_point_cloud(tmp_path / "junk.npy")
    with pytest.raises(InputError, match=r"junk\.npy: unreadable file: not a readable NumPy \.npy file"):
        read_results(tmp_path / "junk.npy")


def test_empty_files(tmp_path):
    for name, what in (("empty.npz", ".npz archive"), ("empty.npy", ".npy file")):
        (tmp_path / name).write_bytes(b"")
        _assert_unreadable(tmp_path / name, what, "the file is empty")
        _assert_unreadable(tmp_path / name, what, "the file is empty", allow_pickle=False)
    with pytest.raises(InputError, match="empty"):
        read_point_cloud(tmp_path / "empty.npy")
    np.save(tmp_path / "depth.npy", _scene(20, 30)[0])
    with pytest.raises(InputError, match=r"empty\.npy: unreadable file: not a readable NumPy \.npy file"):
        load_input(tmp_path / "depth.npy", intrinsics=K, mask=tmp_path / "empty.npy")  # an empty mask file


def test_truncated_npy(tmp_path):
    np.save(tmp_path / "cloud.npy", _cloud(1000).astype(np.float32))
    raw = (tmp_path / "cloud.npy").read_bytes()
    (tmp_path / "cut.npy").write_bytes(raw[: len(raw) // 2])
    msg = _assert_unreadable(tmp_path / "cut.npy", ".npy file", "truncated")
    assert "(1000, 3) float32" in msg
    (tmp_path / "head.npy").write_bytes(raw[:20])  # cut inside the header
    _assert_unreadable(tmp_path / "head.npy", ".npy file", "header")
    # a pickled dict that is cut short is still refused without allow_pickle, and unreadable with it
    np.save(tmp_path / "d.npy", {"xyz": _cloud()}, allow_pickle=True)
    raw = (tmp_path / "d.npy").read_bytes()
    (tmp_path / "dcut.npy").write_bytes(raw[: len(raw) // 2])
    _assert_unreadable(tmp_path / "dcut.npy", ".npy file", "pickle")
    with pytest.raises(InputError, match="allow_pickle"):
        load_input(tmp_path / "dcut.npy", allow_pickle=False)


def test_raw_pickle_npy_still_loads(tmp_path):
    # ndarray.dump writes a bare pickle (no .npy header); np.load reads it with allow_pickle
    pts = _cloud()
    np.array({"xyz": pts}, dtype=object).dump(tmp_path / "dumped.npy")
    np.testing.assert_allclose(load_input(tmp_path / "dumped.npy").points, pts)
    with pytest.raises(InputError, match="allow_pickle"):
        load_input(tmp_path / "dumped.npy", allow_pickle=False)


# ------------------------------------------------------------------------------------------ writers


def _grasps(m=5, seed=0):
    rng = np.random.default_rng(seed)
    contacts = rng.uniform(-0.05, 0.05, (m, 3)) + np.array([0.0, 0.0, 0.6])
    b = rng.normal(size=(m, 3))
    a = rng.normal(size=(m, 3))
    widths = rng.uniform(0.01, 0.08, m)
    poses = grasp_poses(contacts, a, b, widths)
    scores = np.sort(rng.uniform(0.3, 1.0, m))[::-1].copy()
    return poses, scores, widths, contacts


def test_write_results_round_trip(tmp_path):
    poses, scores, widths, contacts = _grasps()
    T = make_transform(random_rotation(rng=1), np.array([1.0, 0.2, 0.5]))
    final = scores * 0.7
    paths = write_results(
        tmp_path / "out",
        poses,
        scores,
        widths,
        final_scores=final,
        contacts=contacts,
        T_robot_camera=T,
        metadata={"model": "test"},
    )
    assert set(paths) == {"json", "npz", "graspnet"}
    js = read_results(paths["json"])
    nz = read_results(paths["npz"])
    for res in (js, nz):
        np.testing.assert_allclose(res["poses_camera"], poses, atol=1e-12)
        np.testing.assert_allclose(res["scores"], scores)
        np.testing.assert_allclose(res["final_scores"], final)
        np.testing.assert_allclose(res["widths"], widths)
        np.testing.assert_allclose(res["openings"], opening_from_width(widths))
        np.testing.assert_allclose(res["contacts"], contacts)
        np.testing.assert_allclose(res["poses_robot"], T @ poses, atol=1e-12)
        assert res["metadata"] == {"model": "test"}
    # quaternions (xyzw) describe the same rotations
    np.testing.assert_allclose(quaternion_to_matrix(js["quaternions_camera"]), poses[:, :3, :3], atol=1e-9)
    doc = json.loads(paths["json"].read_text())
    assert doc["quaternion_order"] == "xyzw" and len(doc["grasps"]) == 5
    np.testing.assert_allclose(doc["grasps"][0]["robot"]["position"], (T @ poses[0])[:3, 3])
    gn = read_results(paths["graspnet"])
    assert gn["graspnet"].shape == (5, 17)
    np.testing.assert_allclose(gn["poses_camera"], poses, atol=1e-12)
    np.testing.assert_allclose(gn["openings"], opening_from_width(widths))
    np.testing.assert_allclose(gn["scores"], final)


@pytest.mark.parametrize("offset", [0.1, 0.04])
def test_tcp_and_pregrasp_poses_in_every_format(tmp_path, offset):
    """The Franka TCP at the grasp and pre-grasp, robot frame, against the gripper geometry by hand."""
    poses, scores, widths, contacts = _grasps()
    T = make_transform(random_rotation(rng=2), np.array([0.6, -0.1, 0.4]))
    paths = write_results(tmp_path / "o", poses, scores, widths, contacts=contacts, T_robot_camera=T,
                          pregrasp_offset=offset, formats=("json", "npz"))
    robot = T @ poses
    approach = robot[:, :3, 2]
    # the TCP lies 0.1034 m along the approach from the gripper origin, between the finger pads
    tcp_position = robot[:, :3, 3] + 0.1034 * approach
    for res in (read_results(paths["json"]), read_results(paths["npz"])):
        assert res["pregrasp_offset"] == pytest.approx(offset)
        tcp, pre = res["tcp_robot"], res["pregrasp_tcp_robot"]
        np.testing.assert_allclose(tcp[:, :3, 3], tcp_position, atol=1e-12)
        np.testing.assert_allclose(pre[:, :3, 3], tcp_position - offset * approach, atol=1e-12)
        # panda_hand orientation: z is the approach, the fingers close along y (the gripper's x)
        np.testing.assert_allclose(tcp[:, :3, 2], approach, atol=1e-12)
        np.testing.assert_allclose(np.abs(np.einsum("mi,mi->m", tcp[:, :3, 1], robot[:, :3, 0])), 1.0,
                                   atol=1e-12)
        np.testing.assert_allclose(pre[:, :3, :3], tcp[:, :3, :3], atol=1e-12)
    doc = json.loads(paths["json"].read_text())
    g = doc["grasps"][0]
    np.testing.assert_allclose(quaternion_to_matrix(np.array(g["robot_tcp"]["quaternion_xyzw"])),
                               np.asarray(g["robot_tcp"]["pose"])[:3, :3], atol=1e-9)
    assert "tcp" in doc["frames"] and doc["pregrasp_offset"] == pytest.approx(offset)
    with pytest.raises(ValueError, match="pregrasp_offset"):
        write_results(tmp_path / "bad", poses, scores, widths, T_robot_camera=T, pregrasp_offset=-0.1)


def test_write_results_minimal_and_errors(tmp_path):
    poses, scores, widths, _ = _grasps(3)
    paths = write_results(tmp_path, poses, scores, widths, formats=("json",), name="g")
    assert list(paths) == ["json"] and paths["json"].name == "g.json"
    res = read_results(paths["json"])
    assert "poses_robot" not in res and "contacts" not in res and "tcp_robot" not in res
    with pytest.raises(ValueError, match="widths"):
        write_results(tmp_path, poses, scores, widths[:2])
    with pytest.raises(ValueError, match="formats"):
        write_results(tmp_path, poses, scores, widths, formats=("xml",))
    bad = scores.copy()
    bad[0] = np.nan
    with pytest.raises(ValueError, match="scores"):
        write_results(tmp_path, poses, bad, widths)
    empty = write_results(tmp_path / "e", np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0))
    assert read_results(empty["json"])["poses_camera"].shape == (0, 4, 4)


def test_graspnet_convention():
    # a top-down grasp in the camera frame: approach +z (into the scene), closing +x, base at z = 0.5
    T = make_transform(np.eye(3), np.array([0.0, 0.0, 0.5]))[None]
    g = poses_to_graspnet(T, [0.06], [0.9], object_ids=4)[0]
    assert g[0] == 0.9 and g[1] == 0.06 and g[2] == 0.02 and g[3] == pytest.approx(GRASPNET_DEPTH)
    R = g[4:13].reshape(3, 3)
    np.testing.assert_allclose(R[:, 0], [0, 0, 1])  # GraspNet x = approach = our z
    np.testing.assert_allclose(R[:, 1], [1, 0, 0])  # GraspNet y = closing = our x
    assert np.linalg.det(R) == pytest.approx(1.0)
    t = g[13:16]
    # finger tips coincide: t + depth * approach = base + finger_tip_z * approach
    np.testing.assert_allclose(t + g[3] * R[:, 0], [0, 0, 0.5 + PANDA.finger_tip_z])
    # GraspNet's palm face (t - 0.02 x) lands on the Panda finger base
    np.testing.assert_allclose(t - 0.02 * R[:, 0], [0, 0, 0.5 + PANDA.finger_joint_z], atol=1e-12)
    assert g[16] == 4
    # depth 0.0088 puts the GraspNet point at the finger-pad centre
    g2 = poses_to_graspnet(T, [0.06], [0.9], depth=PANDA.finger_tip_z - 0.1034)[0]
    np.testing.assert_allclose(g2[13:16], [0, 0, 0.5 + 0.1034])
    back, openings, scores = graspnet_to_poses(np.stack([g, g2]))
    np.testing.assert_allclose(openings, [0.06, 0.06])
    np.testing.assert_allclose(scores, [0.9, 0.9])
    np.testing.assert_allclose(back, np.concatenate([T, T]), atol=1e-12)
    with pytest.raises(ValueError, match="array"):
        graspnet_to_poses(np.zeros((2, 16)))


def test_pickle_is_not_used_for_npz(tmp_path):
    # an object array inside an .npz is refused (np.load with allow_pickle=False)
    np.savez(tmp_path / "obj.npz", depth=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError, match=r"obj\.npz"):
        load_input(tmp_path / "obj.npz")
