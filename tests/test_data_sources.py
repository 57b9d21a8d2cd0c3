"""Mesh sources and cleaning (pcfgrasp.data.sources)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from pcfgrasp.data.objects import make_object
from pcfgrasp.data.sources import (
    BadObjectError,
    clean_mesh,
    iter_objects,
    list_acronym,
    list_folder,
    list_procedural,
    list_pybullet_data,
    load_mesh_file,
    load_object,
    pybullet_data_root,
)


@pytest.fixture(scope="module")
def pybullet_items() -> dict:
    return {it.name: it for it in list_pybullet_data()}


def test_pybullet_listing_reads_the_installed_package(pybullet_items: dict) -> None:
    root = pybullet_data_root()
    for name in ("pybullet_data/duck_vhacd", "pybullet_data/teddy_vhacd", "pybullet_data/objects/mug"):
        assert name in pybullet_items
    randoms = [it for it in pybullet_items.values() if it.category == "random_urdf"]
    assert len(randoms) == 1000
    for it in pybullet_items.values():
        assert Path(it.path).is_relative_to(root) and it.source == "pybullet_data"
    assert not any(it.category == "random_urdf" for it in list_pybullet_data(include_random=False))


def test_pybullet_duck_teddy_mug(pybullet_items: dict) -> None:
    duck = load_object(pybullet_items["pybullet_data/duck_vhacd"])
    assert duck.mesh.is_watertight and duck.mesh.body_count == 1
    assert 0.05 < duck.extents.max() < 0.1 and duck.mass == pytest.approx(0.1) and duck.friction == 1.0
    assert duck.mesh_file.endswith("duck.obj") and duck.urdf_file.endswith("duck_vhacd.urdf")
    teddy = load_object(pybullet_items["pybullet_data/teddy_vhacd"])  # 15 overlapping convex pieces
    assert "union" in teddy.params["repair"]
    assert teddy.mesh.is_watertight and teddy.mesh.body_count == 1 and teddy.mesh.volume > 0
    assert 0.08 < teddy.extents.max() < 0.1
    mug = load_object(pybullet_items["pybullet_data/objects/mug"])  # body + open handle tube
    assert mug.mesh.is_watertight and mug.mesh.euler_number == 0  # one handle hole
    with pytest.raises(BadObjectError) as err:
        load_object(pybullet_items["pybullet_data/plane"])
    assert err.value.reason == "too_large"


def test_random_urdfs_skip_and_count(pybullet_items: dict) -> None:
    items = [pybullet_items[f"pybullet_data/random_urdfs/{i:03d}/{i:03d}"] for i in range(6)]
    counts: dict[str, int] = {}
    objs = list(iter_objects(items, counts=counts))
    assert counts.get("ok", 0) == len(objs) >= 4
    assert sum(counts.values()) == len(items)
    for o in objs:
        assert o.mesh.is_watertight and o.volume > 0 and 0.02 < o.extents.max() < 0.2
    hull = load_object(items[0], multi_body="hull")
    assert hull.params["repair"][-1] == "hull" and hull.mesh.is_convex


def test_folder_source_with_good_repaired_and_broken_files(tmp_path: Path) -> None:
    (tmp_path / "boxes").mkdir()
    box = trimesh.creation.box((40.0, 30.0, 20.0))  # millimetres
    box.export(tmp_path / "boxes" / "box.stl")
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2], process=False)  # one side missing
    open_box.export(tmp_path / "boxes" / "open_box.ply")
    (tmp_path / "broken.stl").write_bytes(
        b"solid nonsense\n facet normal oops\nendsolid\n" + b"\x00\xff" * 50
    )
    fin = trimesh.Trimesh(
        np.array([[0, 0, 0], [50, 0, 0], [0, 50, 0], [0, -50, 0], [0, 0, 50]], float),
        np.array([[0, 1, 2], [0, 3, 1], [1, 0, 4]]),
        process=False,
    )  # three triangles on one edge: not a surface
    fin.export(tmp_path / "fin.obj")
    (tmp_path / "notes.txt").write_text("not a mesh")
    items = list_folder(tmp_path, scale=0.001)
    assert [it.name for it in items] == [
        "folder/boxes/box.stl",
        "folder/boxes/open_box.ply",
        "folder/broken.stl",
        "folder/fin.obj",
    ]
    assert items[0].category == "boxes" and items[2].category == "broken"
    counts: dict[str, int] = {}
    objs = list(iter_objects(items, counts=counts, density=800.0))
    assert [o.name for o in objs] == ["folder/boxes/box.stl", "folder/boxes/open_box.ply"]
    assert counts["ok"] == 2 and counts["not_watertight"] == 1 and sum(counts.values()) == 4
    assert objs[0].mesh.volume == pytest.approx(0.04 * 0.03 * 0.02)
    assert objs[0].mass == pytest.approx(800.0 * 0.04 * 0.03 * 0.02)
    assert objs[1].mesh.is_watertight and objs[1].mesh.volume == pytest.approx(0.04 * 0.03 * 0.02)
    with pytest.raises(BadObjectError) as err:
        load_object(items[3])
    assert err.value.reason == "not_watertight" and isinstance(err.value, ValueError)
    fixed = load_object(items[3], convex_hull_fallback=True)
    assert fixed.params["repair"][-1] == "convex_hull" and fixed.mesh.is_watertight
    with pytest.raises(BadObjectError):
        list(iter_objects(items, skip_bad=False))
    tiny = load_mesh_file(tmp_path / "boxes" / "box.stl", scale=0.001, name="b", category="c")
    assert tiny.name == "b" and tiny.category == "c" and tiny.density == 500.0


def test_clean_mesh_checks() -> None:
    box = trimesh.creation.box((0.05, 0.05, 0.05))
    mesh, steps = clean_mesh(box)
    assert steps == ["repair"] and mesh.volume == pytest.approx(0.05**3)
    with pytest.raises(BadObjectError, match="too_small"):
        clean_mesh(trimesh.creation.box((0.002, 0.002, 0.002)))
    bad = box.copy()
    bad.vertices[0] = np.nan
    with pytest.raises(BadObjectError, match="non_finite"):
        clean_mesh(bad)
    two = trimesh.util.concatenate([box, box.copy().apply_translation((0.2, 0, 0))])
    with pytest.raises(BadObjectError, match="multi_body"):
        clean_mesh(two, multi_body="reject")
    largest, steps = clean_mesh(two, multi_body="largest")
    assert steps[-1] == "largest" and largest.volume == pytest.approx(0.05**3)
    with pytest.raises(ValueError, match="multi_body"):
        clean_mesh(box, multi_body="merge")


def test_procedural_items() -> None:
    items = list_procedural([("mug", 3), ("apple", 8)])
    assert [it.name for it in items] == ["mug_000003", "apple_000008"]
    obj = load_object(items[1])
    ref = make_object("apple", 8)
    assert obj.mesh.vertices.tobytes() == ref.mesh.vertices.tobytes()
    heavy = load_object(items[1], density=2000.0)
    assert heavy.mass == pytest.approx(2000.0 * ref.volume)


def test_acronym_source(acronym_dir: Path) -> None:
    items = list_acronym(acronym_dir / "examples" / "grasps", mesh_root=acronym_dir / "examples")
    assert [it.category for it in items] == ["Mug", "Table"]
    mug = load_object(items[0])
    assert mug.source == "acronym" and mug.grasp_file == items[0].path and mug.category == "Mug"
    assert mug.scale == pytest.approx(0.0002682457830986903)
    assert mug.mesh.is_watertight and mug.params["n_grasps"] == 2000 and mug.params["n_success"] == 1290
    assert mug.density == 150.0 and mug.friction == 1.0
    raw = trimesh.load(
        acronym_dir / "examples" / "meshes" / "Mug" / "10f6e09036350e92b3f21f1137c3c347.obj", force="mesh"
    )
    assert np.allclose(mug.mesh.bounds, raw.bounds * mug.scale, atol=1e-9)  # the grasp frame is kept
    table = load_object(items[1])
    assert 0.1 < table.extents.max() < 0.3
    counts: dict[str, int] = {}
    missing = list_acronym([acronym_dir / "examples" / "grasps" / "nope.h5"])
    assert list(iter_objects(missing, counts=counts)) == [] and counts == {"unreadable": 1}
