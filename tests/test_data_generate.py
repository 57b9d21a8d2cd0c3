from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from pcfgrasp.cli import main
from pcfgrasp.data.generate import GenerateConfig, generate, plan_tasks
from pcfgrasp.data.inspect import plot_samples, summarize
from pcfgrasp.data.shards import ShardReader

# One small training object, few views and grasps: the whole pipeline in seconds.
TINY = GenerateConfig(
    seed=7,
    n_train_per_category=1,
    n_val_per_category=0,
    n_test_per_category=0,
    n_views=3,
    n_candidates=30,
    n_verify=12,
    min_success=1,
    labeller="physics",
)


def _digest(root) -> dict[str, str]:
    files = sorted(p for p in root.rglob("*.h5"))
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("data") / "a"
    manifest = generate(root, TINY, workers=1, limit=1, show_progress=False)
    return root, manifest


@pytest.mark.slow
def test_pipeline_writes_labels_views_and_manifest(tiny_dataset) -> None:
    root, m = tiny_dataset
    assert m["counts"]["ok"] == 1, m["skipped"]
    (res,) = m["results"]
    assert res["n_verified"] == 12 and res["n_views"] >= 1
    assert (root / "manifest.json").exists()
    on_disk = json.loads((root / "manifest.json").read_text())
    assert on_disk["config"] == TINY.to_dict()
    assert on_disk["objects"][0]["labels_seed"] == m["objects"][0]["labels_seed"]
    shard = ShardReader(next((root / "train").glob("shard-*.h5")))
    v = shard.view(0)
    assert v["points"].shape == (1024, 3) and v["completion"].shape == (2048, 3)
    # contacts in the camera frame lie on the visible object's surface region (near the partial points)
    if len(v["width"]):
        d = np.linalg.norm(v["contact_points"].reshape(-1, 1, 3) - v["completion"][None], axis=-1).min(1)
        assert np.median(d) < 0.01
    assert not list(root.rglob(".*tmp*"))  # no temporary files left behind


@pytest.mark.slow
def test_same_seed_same_bytes_and_resume(tiny_dataset, tmp_path) -> None:
    root, _ = tiny_dataset
    before = _digest(root)
    mtimes = {p: p.stat().st_mtime_ns for p in root.rglob("*.h5")}
    again = generate(root, TINY, workers=1, limit=1, show_progress=False)  # resume: nothing to redo
    assert again["counts"]["ok"] == 1
    assert {p: p.stat().st_mtime_ns for p in root.rglob("*.h5")} == mtimes
    other = tmp_path / "b"
    generate(other, TINY, workers=2, limit=1, show_progress=False)
    assert _digest(other) == before


@pytest.mark.slow
def test_other_config_in_same_folder_is_refused(tiny_dataset) -> None:
    root, _ = tiny_dataset
    with pytest.raises(ValueError, match=r"another config.*seed"):
        generate(root, GenerateConfig(seed=8), limit=1, show_progress=False)
    with pytest.raises(ValueError, match="differs in label_density"):
        generate(root, replace(TINY, label_density=None), limit=1, show_progress=False)


def test_label_density_config_and_old_manifests() -> None:
    from pcfgrasp.data.generate import _label_density
    from pcfgrasp.data.objects import make_object

    assert GenerateConfig().label_density == 150.0  # ACRONYM's convention
    laptop = make_object("laptop", 1)
    assert laptop.density > 500
    assert _label_density(laptop, GenerateConfig()) == 150.0
    assert _label_density(laptop, GenerateConfig(label_density=None)) == laptop.density
    for bad in (0, -5.0, float("nan"), "heavy", True):
        with pytest.raises(ValueError, match="label_density"):
            GenerateConfig(label_density=bad)
    # a manifest written before the field existed meant each object's own density
    old = GenerateConfig().to_dict()
    del old["label_density"]
    assert GenerateConfig.from_dict(old).label_density is None
    # ... and shake-tested free-floating candidates (data v1)
    del old["labeller"]
    assert GenerateConfig.from_dict(old).labeller == "physics"
    assert GenerateConfig().labeller == "pad_rays"
    assert GenerateConfig.from_dict(GenerateConfig().to_dict()) == GenerateConfig()


def _mesh_folder(tmp_path):
    folder = tmp_path / "meshes"
    (folder / "blocks").mkdir(parents=True)
    trimesh.creation.box(extents=(0.05, 0.04, 0.06)).export(folder / "blocks" / "good.stl")
    (folder / "blocks" / "broken.obj").write_text("this is not a mesh\n")
    open_box = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    open_box.update_faces(np.arange(len(open_box.faces)) > 1)
    open_box.export(folder / "blocks" / "open.stl")
    return folder


def test_bad_objects_are_skipped_and_reported(tmp_path) -> None:
    folder = _mesh_folder(tmp_path)
    cfg = GenerateConfig(
        n_train_per_category=0,
        n_val_per_category=0,
        n_test_per_category=0,
        extra_sources=(f"folder:{folder}",),
    )
    names = [t.name for t in plan_tasks(cfg)]
    assert len(names) == 3
    m = generate(tmp_path / "out", cfg, stages=("objects",), show_progress=False)
    skipped = {s["name"]: s["reason"] for s in m["skipped"]}
    assert any("broken" in n for n in skipped)
    assert any("good" in r["name"] and r["status"] == "ok" for r in m["results"])
    assert sum(m["counts"]["skipped_by_reason"].values()) == len(skipped) >= 1


@pytest.mark.slow
def test_ray_backend_on_a_local_instance(tmp_path) -> None:
    pytest.importorskip("ray")
    folder = _mesh_folder(tmp_path)
    cfg = GenerateConfig(
        n_train_per_category=0,
        n_val_per_category=0,
        n_test_per_category=0,
        extra_sources=(f"folder:{folder}",),
    )
    ray_m = generate(
        tmp_path / "ray", cfg, stages=("objects",), backend="ray", workers=1, show_progress=False
    )
    local = generate(tmp_path / "local", cfg, stages=("objects",), show_progress=False)
    strip = [{k: r[k] for k in ("name", "status", "reason")} for r in ray_m["results"]]
    assert strip == [{k: r[k] for k in ("name", "status", "reason")} for r in local["results"]]
    assert (tmp_path / "ray" / "meshes").is_dir()


@pytest.mark.slow
def test_inspect_statistics_picture_and_cli(tiny_dataset, tmp_path, capsys) -> None:
    root, _ = tiny_dataset
    stats = summarize(root)
    assert stats["splits"]["train"]["shards"] == 1
    png = plot_samples(root, tmp_path / "x.png", n=1)
    assert png.stat().st_size > 10_000
    assert main(["data", "inspect", str(root), "--png", str(tmp_path / "y.png"), "--samples", "1"]) == 0
    assert "train" in capsys.readouterr().out
    assert main(["data", "inspect", str(tmp_path / "missing")]) == 2


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="noise"):
        GenerateConfig(noise="loud")
    with pytest.raises(ValueError, match="n_views"):
        GenerateConfig(n_views=0)
    with pytest.raises(ValueError, match="extra_sources"):
        GenerateConfig(extra_sources=("ftp:x",))
    assert GenerateConfig.from_dict(TINY.to_dict()) == TINY


def test_views_without_labels_for_completion_training(tmp_path) -> None:
    m = generate(tmp_path / "c", TINY, stages=("objects", "views"), limit=1, show_progress=False)
    assert m["counts"]["ok"] == 1 and m["counts"]["verified_grasps"] == 0
    shard = ShardReader(next((tmp_path / "c" / "train").glob("shard-*.h5")))
    v = shard.view(0)
    assert v["contact_points"].shape == (0, 2, 3) and v["completion"].shape == (2048, 3)
    assert not (tmp_path / "c" / "grasps").exists()


@pytest.mark.slow
def test_v2_labels_every_resting_pose_in_context(tmp_path) -> None:
    from pcfgrasp.data.acronym import read_acronym
    from pcfgrasp.data.quality import PadRayConfig
    from pcfgrasp.data.table import hand_above_table

    cfg = dataclasses.replace(TINY, labeller="pad_rays", max_poses=3, n_candidates=40, n_views=6)
    root = tmp_path / "v2"
    m = generate(root, cfg, workers=1, limit=1, show_progress=False)
    assert m["counts"]["ok"] == 1, m["skipped"]
    (h5,) = sorted((root / "grasps").glob("*.h5"))
    g = read_acronym(h5, load_mesh=False)
    poses = g.extra["object/resting_poses"].reshape(-1, 4, 4)
    probs = g.extra["object/resting_probabilities"]
    pose_index, quality = g.qualities["pcfgrasp/pose_index"], g.qualities["pcfgrasp/quality"]
    assert 1 <= len(poses) <= 3 and np.all(np.diff(probs) <= 0)
    assert set(np.unique(pose_index)) <= set(range(len(poses)))
    assert np.array_equal(g.success, quality >= PadRayConfig().threshold)  # every candidate is labelled
    for p, T_pose in enumerate(poses):  # every grasp is possible on the table in its pose
        sel = pose_index == p
        assert np.all(hand_above_table(T_pose[None] @ g.transforms[sel], 0.1))
    shard = ShardReader(next((root / "train").glob("*.h5")))
    assert len(shard.names) == len(poses)  # one contact set per resting pose
    obj = np.asarray(shard.views["object"])
    assert len(obj) >= 1 and set(np.unique(obj)) <= set(range(len(poses)))
    for o in np.unique(obj):  # each view shows the object in the pose whose contacts it uses
        c = shard.object_contacts(int(o))
        assert len(c.width) == int((g.success & g.contact_valid & (pose_index == o)).sum())
