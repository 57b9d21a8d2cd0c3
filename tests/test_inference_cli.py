"""``pcfgrasp predict`` / ``pcfgrasp demo``: input formats, output files, and one-line errors for bad input.

The networks are random compact ones (a saved checkpoint or ``--allow-untrained``); the weights folder is
pointed at an empty directory so that the tests never depend on installed weights.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pcfgrasp.cli import main
from pcfgrasp.geometry import matrix_to_quaternion
from pcfgrasp.inference.cli import read_transform
from pcfgrasp.inference.demo import demo_scene
from pcfgrasp.inference.readers import read_results
from pcfgrasp.inference.writers import write_depth_png, write_point_cloud
from pcfgrasp.models import GraspNetConfig, build_model, save_model


@pytest.fixture(autouse=True)
def _no_installed_weights(tmp_path_factory, monkeypatch) -> None:
    monkeypatch.setenv("PCFGRASP_WEIGHTS_DIR", str(tmp_path_factory.mktemp("no_weights")))


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """Input files of one rendered box view in every supported form, plus a random checkpoint."""
    from PIL import Image

    d = tmp_path_factory.mktemp("inputs")
    s = demo_scene("box", seed=1).observation
    segmap = s.mask.astype(np.int32)
    segmap[:10, :10] = 2  # a second label: the target must be chosen
    out = {"dir": d}
    rgb = np.zeros((*s.depth.shape, 3), np.uint8)
    np.savez(d / "scene.npz", depth=s.depth, K=s.K, segmap=segmap, rgb=rgb)
    out["npz"] = d / "scene.npz"
    out["png"] = write_depth_png(d / "depth.png", s.depth)
    Image.fromarray((s.mask * 255).astype(np.uint8)).save(d / "mask.png")
    out["mask"] = d / "mask.png"
    K = s.K
    (d / "K.json").write_text(json.dumps({"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2],
                                          "width": s.depth.shape[1], "height": s.depth.shape[0]}))
    out["K"] = d / "K.json"
    T = s.T_robot_camera
    (d / "T.json").write_text(json.dumps({"position": T[:3, 3].tolist(),
                                          "quaternion_xyzw": np.asarray(matrix_to_quaternion(T)).tolist()}))
    out["T"] = d / "T.json"
    out["T_matrix"] = T
    model = build_model(GraspNetConfig.preset("compact"))
    out["ckpt"] = save_model(model, d / "ckpt" / "net.safetensors")
    return out


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


# ----------------------------------------------------------------------------------------------- success


def test_predict_npz_with_robot_frame(files, tmp_path, capsys) -> None:
    out = tmp_path / "out"
    rc, stdout, err = _run(["predict", str(files["npz"]), "--segment-id", "1", "--camera-to-robot",
                            str(files["T"]), "--checkpoint", str(files["ckpt"]), "--out", str(out),
                            "--max-grasps", "5", "--top", "3", "--no-collision"], capsys)
    assert rc == 0, err
    assert "rank" in stdout and "wrote" in stdout and err == ""
    doc = json.loads((out / "grasps.json").read_text())
    assert 0 < len(doc["grasps"]) <= 5
    g = doc["grasps"][0]
    for frame in ("camera", "robot"):
        assert np.asarray(g[frame]["pose"]).shape == (4, 4)
        assert len(g[frame]["position"]) == 3 and len(g[frame]["quaternion_xyzw"]) == 4
    for key in ("width", "opening", "score", "final_score"):
        assert key in g
    res = read_results(out / "grasps.npz")
    assert np.allclose(res["poses_robot"], files["T_matrix"] @ res["poses_camera"], atol=1e-6)
    # what a Franka controller commands: the TCP 0.1034 m along the approach, the pre-grasp 10 cm behind
    robot = res["poses_robot"]
    tcp = robot[:, :3, 3] + 0.1034 * robot[:, :3, 2]
    assert np.allclose(res["tcp_robot"][:, :3, 3], tcp, atol=1e-9)
    assert np.allclose(res["pregrasp_tcp_robot"][:, :3, 3], tcp - 0.1 * robot[:, :3, 2], atol=1e-9)
    assert np.allclose(np.asarray(g["robot_tcp"]["position"]), res["tcp_robot"][0, :3, 3], atol=1e-9)
    gn = np.load(out / "grasps_graspnet.npy")
    assert gn.shape == (len(doc["grasps"]), 17)
    assert (out / "grasps_cloud.npz").is_file()


def test_predict_depth_png_with_pictures_untrained(files, tmp_path, capsys) -> None:
    out = tmp_path / "png_out"
    rc, stdout, err = _run(["predict", str(files["png"]), "--depth-scale", "0.001", "--intrinsics",
                            str(files["K"]), "--mask", str(files["mask"]), "--allow-untrained", "--out",
                            str(out), "--max-grasps", "4", "--png", "--html", "--quiet", "--no-collision"],
                           capsys)
    assert rc == 0, err
    assert "UNTRAINED" in err and "Traceback" not in err
    listed = stdout.split()
    assert str(out / "grasps.png") in listed and str(out / "grasps.html") in listed
    assert (out / "grasps.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "UNTRAINED" in (out / "grasps.html").read_text()
    assert json.loads((out / "grasps.json").read_text())["T_robot_camera"] is None


def test_predict_completion_collision_option_reaches_the_planner(files, tmp_path, capsys) -> None:
    out = tmp_path / "cc_out"
    rc, _, err = _run(["predict", str(files["npz"]), "--segment-id", "1", "--checkpoint", str(files["ckpt"]),
                       "--out", str(out), "--max-grasps", "3", "--completion-collision-min-points", "2"],
                      capsys)
    assert rc == 0, err
    config = json.loads((out / "grasps.json").read_text())["metadata"]["config"]
    assert config["completion_collision_min_points"] == 2
    rc, _, err = _run(["predict", str(files["npz"]), "--segment-id", "1", "--checkpoint", str(files["ckpt"]),
                       "--out", str(out), "--completion-collision-min-points", "-1"], capsys)
    assert rc != 0 and "completion_collision_min_points" in err and "Traceback" not in err


def test_predict_ten_million_point_cloud_is_downsampled(tmp_path, capsys) -> None:
    n = 10_000_000
    side = 3163  # a 0.5 m x 0.5 m slanted square of ~3163 x 3163 points, 0.8 m from the camera
    i = np.arange(n, dtype=np.int64)
    pts = np.empty((n, 3), dtype=np.float32)
    pts[:, 0] = (i % side) * np.float32(0.5 / side)
    pts[:, 1] = (i // side) * np.float32(0.5 / side)
    pts[:, 2] = 0.8 + 0.2 * pts[:, 0]
    del i
    np.save(tmp_path / "big.npy", pts)
    del pts
    rc, _, err = _run(["predict", str(tmp_path / "big.npy"), "--allow-untrained", "--out",
                       str(tmp_path / "o"), "--max-grasps", "3", "--quiet", "--no-collision"], capsys)
    assert rc == 0, err
    doc = json.loads((tmp_path / "o" / "grasps.json").read_text())
    assert len(doc["grasps"]) == 3 and doc["metadata"]["n_input_points"] == n


def test_predict_filters_collisions_by_default(files, tmp_path, capsys) -> None:
    # random weights: nearly every grasp of a random network hits the box or the table
    argv = ["predict", str(files["npz"]), "--segment-id", "1", "--checkpoint", str(files["ckpt"]),
            "--max-grasps", "50", "--quiet"]
    runs = {}
    for name, extra in (("default", []), ("off", ["--no-collision"]), ("loose", ["--no-opening-fit-check"])):
        rc, _, err = _run([*argv, "--out", str(tmp_path / name), *extra], capsys)
        assert rc == 0, err
        runs[name] = json.loads((tmp_path / name / "grasps.json").read_text())
    assert runs["default"]["metadata"]["config"]["collision"] is True
    assert runs["off"]["metadata"]["config"]["collision"] is False
    assert runs["default"]["metadata"]["config"]["opening_fit_check"] is True
    assert runs["loose"]["metadata"]["config"]["opening_fit_check"] is False
    assert len(runs["default"]["grasps"]) <= len(runs["loose"]["grasps"])
    assert len(runs["default"]["grasps"]) < len(runs["off"]["grasps"]) == 50


def test_demo_untrained_and_refusal(tmp_path, capsys) -> None:
    rc, stdout, err = _run(["demo", "--out", str(tmp_path / "d"), "--object", "box"], capsys)
    assert rc == 2 and "--allow-untrained" in err and len(err.strip().splitlines()) == 1
    rc, stdout, err = _run(["demo", "--out", str(tmp_path / "d"), "--object", "box", "--allow-untrained",
                            "--top", "3"], capsys)
    assert rc == 0, err
    assert stdout.count("UNTRAINED") >= 2 and "rank" in stdout and "demo time" in stdout
    for name in ("demo.png", "demo.html", "grasps.json", "grasps_graspnet.npy"):
        assert (tmp_path / "d" / name).is_file(), name
    html = (tmp_path / "d" / "demo.html").read_text()
    assert "UNTRAINED" in html and "<script src" not in html


def test_demo_survey_labeller_verdict(files, tmp_path, capsys) -> None:
    """The survey's verdict comes from the labeller, whatever the network: a book lying flat (seed 0: 4.9 cm
    thick, 24-26 cm across) has no grasp from the table; a banana (3.3 cm high) has many."""
    out = tmp_path / "s"
    rc, stdout, err = _run(["demo", "--survey", "1", "--objects", "book,banana", "--checkpoint",
                            str(files["ckpt"]), "--out", str(out), "--threads", "1"], capsys)
    assert rc == 0, err
    doc = json.loads((out / "survey.json").read_text())
    rows = {r["category"]: r for r in doc["rows"]}
    assert set(rows) == {"book", "banana"} and doc["planner"]["collision"] is True
    assert rows["book"]["label_candidates"] == 0 and rows["book"]["label_successes"] == 0
    assert rows["banana"]["label_successes"] > 100
    for r in rows.values():
        assert r["collisions"] <= r["checked"] and 0 <= r["grasps"] <= 50
    table = (out / "survey.md").read_text()
    assert "| book | 1 | 0 | 0 |" in table and "| banana | 1 | 1 | 1 |" in table and table.strip() in stdout
    for argv, text in ((["--survey", "0"], "--survey"), (["--objects", "book"], "--objects"),
                       (["--survey", "1", "--objects", "spaceship"], "spaceship"),
                       (["--survey", "1", "--no-collision"], "--no-collision")):
        rc, _, err = _run(["demo", "--checkpoint", str(files["ckpt"]), "--out", str(out), *argv], capsys)
        assert rc != 0 and text in err and len(err.strip().splitlines()) == 1, (argv, err)


# ------------------------------------------------------------------------------------------- bad inputs


def _bad_inputs(files: dict[str, Path], tmp: Path) -> list[tuple[str, list[str], str]]:
    """(case, argv after 'predict', expected text in the error line)."""
    from PIL import Image

    s = np.load(files["npz"])
    depth, K = s["depth"], s["K"]
    (tmp / "garbage.npz").write_bytes(b"this is not a zip file")
    (tmp / "scene.foo").write_text("1 2 3")
    np.savez(tmp / "k23.npz", depth=depth, K=np.ones((2, 3)))
    (tmp / "k22.json").write_text(json.dumps({"K": [[1, 0], [0, 1]]}))
    (tmp / "knan.json").write_text(json.dumps({"fx": float("nan"), "fy": 600, "cx": 320, "cy": 240}))
    Image.fromarray(np.full((10, 12), 255, np.uint8)).save(tmp / "mask_small.png")
    Image.fromarray(np.zeros(depth.shape, np.uint8)).save(tmp / "mask_empty.png")
    tiny = np.zeros(depth.shape, np.uint8)
    ys, xs = np.nonzero(s["segmap"] == 1)
    tiny[ys[:20], xs[:20]] = 255
    Image.fromarray(tiny).save(tmp / "mask_tiny.png")
    np.savez(tmp / "nodepth.npz", depth=np.zeros_like(depth), K=K)
    np.savez(tmp / "nandepth.npz", depth=np.full_like(depth, np.nan), K=K)
    np.savetxt(tmp / "few.xyz", np.random.default_rng(0).random((30, 3)))
    bad = np.random.default_rng(0).random((200, 3))
    bad[5, 1] = np.nan
    np.savetxt(tmp / "nan.xyz", bad)
    bad[5, 1] = np.inf
    write_point_cloud(tmp / "inf.pcd", bad, binary=False)
    (tmp / "T_bad.json").write_text(json.dumps({"matrix": np.ones((4, 4)).tolist()}))
    (tmp / "T_nan.txt").write_text(" ".join(["nan"] * 16))
    np.save(tmp / "scene_dict.npy", {"depth": depth, "K": K, "segmap": s["segmap"]}, allow_pickle=True)
    cloud = tmp / "ok.xyz"
    np.savetxt(cloud, np.random.default_rng(1).random((500, 3)) * 0.1 + [0, 0, 0.8])
    np.savetxt(tmp / "mm.xyz", (np.random.default_rng(1).random((500, 3)) * 0.1 + [0, 0, 0.8]) * 1000)
    kk = json.loads(Path(files["K"]).read_text())
    Kt = np.array([[kk["fx"], 0, kk["cx"]], [0, kk["fy"], kk["cy"]], [0, 0, 1.0]]).T
    (tmp / "k_transposed.json").write_text(json.dumps({"K": Kt.tolist()}))
    (tmp / "k_hd.json").write_text(json.dumps({"fx": 900, "fy": 900, "cx": 960, "cy": 540}))
    # a whole tabletop without a mask: a plane from 0.6 m (image bottom) to 1.7 m (top), 640 x 480
    v = np.arange(480, dtype=np.float32)[:, None]
    plane = np.broadcast_to(1.7 - 1.1 * v / 479, (480, 640)).astype(np.float32)
    np.savez(tmp / "whole_scene.npz", depth=plane,
             K=np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]]))
    np.savez(tmp / "depth_mm_as_m.npz", depth=depth * 1000.0, K=K, segmap=s["segmap"])
    npz, png, mask, kfile = str(files["npz"]), str(files["png"]), str(files["mask"]), str(files["K"])
    pngmm = [png, "--depth-scale", "0.001"]  # a 16-bit PNG and its unit
    return [
        ("missing file", [str(tmp / "nope.npz")], "no such file"),
        ("unreadable file", [str(tmp / "garbage.npz")], "unreadable"),
        ("a directory", [str(tmp)], "not a regular file"),
        ("unknown format", [str(tmp / "scene.foo")], "unknown input format"),
        ("K not 3x3 in the file", [str(tmp / "k23.npz")], "3x3"),
        ("K not 3x3 in intrinsics", [*pngmm, "--intrinsics", str(tmp / "k22.json"), "--mask", mask], "3x3"),
        ("NaN in K", [*pngmm, "--intrinsics", str(tmp / "knan.json"), "--mask", mask], "NaN"),
        ("missing intrinsics", [*pngmm, "--mask", mask], "intrinsics"),
        ("16-bit PNG without its unit", [png, "--intrinsics", kfile, "--mask", mask],
         "--depth-scale: "),
        ("transposed K", [*pngmm, "--intrinsics", str(tmp / "k_transposed.json"),
                          "--mask", mask], "transposed K"),
        ("K of another image size", [*pngmm, "--intrinsics", str(tmp / "k_hd.json"),
                                     "--mask", mask], "principal point"),
        ("point cloud in millimetres", [str(tmp / "mm.xyz")], "in millimetres? divide by 1000"),
        ("depth in millimetres read as metres", [str(tmp / "depth_mm_as_m.npz"), "--segment-id", "1"],
         "--depth-scale 0.001"),
        ("whole scene without a mask", [str(tmp / "whole_scene.npz")], "pass --mask"),
        ("mask and depth shapes differ",
         [*pngmm, "--intrinsics", kfile, "--mask", str(tmp / "mask_small.png")], "shape"),
        ("empty mask", [*pngmm, "--intrinsics", kfile, "--mask", str(tmp / "mask_empty.png")], "empty"),
        ("fewer than 64 valid depth points",
         [*pngmm, "--intrinsics", kfile, "--mask", str(tmp / "mask_tiny.png")], "need 64"),
        ("all depth invalid", [str(tmp / "nodepth.npz")], "invalid"),
        ("all depth NaN", [str(tmp / "nandepth.npz")], "invalid"),
        ("several segmap labels", [npz], "segment_id"),
        ("unknown segment id", [npz, "--segment-id", "9"], "segment_id"),
        ("Contact-GraspNet .npy dict, several labels", [str(tmp / "scene_dict.npy")], "pass --segment-id"),
        ("fewer than 64 points", [str(tmp / "few.xyz")], "at least 64"),
        ("NaN points", [str(tmp / "nan.xyz")], "NaN"),
        ("inf points", [str(tmp / "inf.pcd")], "inf"),
        ("missing mask file", [*pngmm, "--intrinsics", kfile, "--mask", str(tmp / "nomask.png")],
         "no such file"),
        ("non-rigid camera-to-robot", [str(cloud), "--camera-to-robot", str(tmp / "T_bad.json")], "rotation"),
        ("NaN camera-to-robot", [str(cloud), "--camera-to-robot", str(tmp / "T_nan.txt")], "NaN"),
        ("missing camera-to-robot", [str(cloud), "--camera-to-robot", str(tmp / "T_none.json")], "no such"),
        ("reachability without transform", [str(cloud), "--reachability"], "--camera-to-robot"),
        ("fit check off without the full opening",
         [str(cloud), "--opening", "auto", "--no-opening-fit-check"], "opening_fit_check"),
        ("no weights installed", [str(cloud)], "not installed"),
        ("missing checkpoint", [str(cloud), "--checkpoint", str(tmp / "none.safetensors")], "no such"),
    ]


def test_bad_input_gives_one_line_errors(files, tmp_path, capsys) -> None:
    failures = []
    for case, argv, expected in _bad_inputs(files, tmp_path):
        rc, _, err = _run(["predict", *argv, "--out", str(tmp_path / "never")], capsys)
        lines = err.strip().splitlines()
        ok = (rc == 2 and len(lines) == 1 and lines[0].startswith("pcfgrasp predict: error:")
              and expected.lower() in lines[0].lower() and "Traceback" not in err)
        if not ok:
            failures.append(f"{case}: rc={rc} stderr={err!r}")
    assert not failures, "\n".join(failures)
    assert not (tmp_path / "never").exists()


# ---------------------------------------------------------------------------------------- transforms


def test_read_transform_formats(tmp_path) -> None:
    rng = np.random.default_rng(2)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R = q * np.sign(np.linalg.det(q))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.1, -0.2, 0.3]
    np.save(tmp_path / "T.npy", T)
    np.savetxt(tmp_path / "T.txt", T)
    np.savetxt(tmp_path / "T34.csv", T[:3].reshape(1, 12), delimiter=",")
    (tmp_path / "T.json").write_text(json.dumps({"T_robot_camera": T.tolist()}))
    (tmp_path / "T.yaml").write_text(
        f"translation: {T[:3, 3].tolist()}\nquaternion: {np.asarray(matrix_to_quaternion(R)).tolist()}\n"
    )
    (tmp_path / "R.yaml").write_text(f"position: {T[:3, 3].tolist()}\nrotation: {R.tolist()}\n")
    for name in ("T.npy", "T.txt", "T34.csv", "T.json", "T.yaml", "R.yaml"):
        assert np.allclose(read_transform(tmp_path / name), T, atol=1e-9), name
    (tmp_path / "bad.json").write_text(json.dumps({"position": [0, 0, 0]}))
    with pytest.raises(ValueError, match="quaternion"):
        read_transform(tmp_path / "bad.json")
    (tmp_path / "short.txt").write_text("1 2 3")
    with pytest.raises(ValueError, match="4x4"):
        read_transform(tmp_path / "short.txt")
