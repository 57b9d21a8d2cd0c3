"""Procedural objects (pcfgrasp.data.objects) and the train/val/test splits (pcfgrasp.data.splits)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pcfgrasp.data.meshing import (
    extrude_polygon,
    marching_tetrahedra,
    mesh_from_sdf,
    revolve_profile,
    ring_mesh,
    rounded_box,
)
from pcfgrasp.data.objects import (
    CATEGORIES,
    CATEGORY_INFO,
    TEST_CATEGORIES,
    TRAIN_CATEGORIES,
    UNSEEN_CATEGORIES,
    ObjectSpec,
    make_object,
)
from pcfgrasp.data.splits import SplitConfig, make_split, split_from_config

SEEDS = (0, 1, 2)
# hollow or wide vessels (graspable at the rim wall) and the bear (by a limb, ear or the head)
PART_GRASPED = {"bowl", "vase", "wineglass", "mug", "cup", "bear", "tumbler"}


@pytest.fixture(scope="module")
def objects() -> dict[tuple[str, int], ObjectSpec]:
    return {(c, s): make_object(c, s) for c in CATEGORIES for s in SEEDS}


def test_category_sets() -> None:
    assert len(TEST_CATEGORIES) == 10
    assert set(TEST_CATEGORIES) <= set(CATEGORIES)
    assert set(UNSEEN_CATEGORIES) == {"apple", "banana", "bear", "bowl", "mouse"}
    assert set(UNSEEN_CATEGORIES) <= set(TEST_CATEGORIES)
    assert len(set(CATEGORIES) - set(TEST_CATEGORIES)) >= 8
    assert len(CATEGORIES) >= 30  # data v2: at least 30 household categories
    assert not set(TRAIN_CATEGORIES) & set(UNSEEN_CATEGORIES)
    assert set(CATEGORY_INFO) == set(CATEGORIES)


@pytest.mark.parametrize("category", CATEGORIES)
def test_meshes_are_closed_and_realistic(objects: dict, category: str) -> None:
    for seed in SEEDS:
        obj = objects[(category, seed)]
        mesh = obj.mesh
        assert (
            obj.name == f"{category}_{seed:06d}" and obj.category == category and obj.source == "procedural"
        )
        assert obj.instance_seed == seed and obj.scale == 1.0
        assert mesh.is_watertight and mesh.is_winding_consistent, (category, seed)
        assert mesh.body_count == 1
        assert mesh.volume > 1e-6, (category, seed)  # at least 1 cm^3
        ext = np.sort(mesh.extents)
        assert 0.02 <= ext[-1] <= 0.40 and ext[0] >= 0.005, (category, seed, ext)
        assert np.allclose(mesh.center_mass, 0.0, atol=1e-6)  # object frame at the centre of mass
        assert obj.mass == pytest.approx(obj.density * mesh.volume)
        lo, hi = CATEGORY_INFO[category].density
        assert lo <= obj.density <= hi
        assert 0.005 < obj.mass < 3.0 and 0.1 <= obj.friction <= 1.0
        if category not in PART_GRASPED:
            assert mesh.bounding_box_oriented.primitive.extents.min() <= 0.08, (category, seed)


def test_specific_dimensions(objects: dict) -> None:
    for s in SEEDS:
        bottle = objects[("bottle", s)].mesh.extents
        assert 0.18 <= bottle[2] <= 0.30 and 0.05 <= bottle[0] <= 0.08
        mug = objects[("mug", s)].mesh
        assert mug.euler_number == 0  # one handle hole: the thin wall and handle came out intact
        assert 0.085 <= mug.extents[2] <= 0.115
        glass = objects[("wineglass", s)].mesh.extents
        assert 0.15 <= glass[2] <= 0.23
        mouse = np.sort(objects[("mouse", s)].mesh.extents)
        assert 0.030 <= mouse[0] <= 0.045 and 0.09 <= mouse[2] <= 0.13
        book = np.sort(objects[("book", s)].mesh.extents)
        assert 0.01 <= book[0] <= 0.05 and 0.17 <= book[2] <= 0.26


def test_deterministic_and_seed_dependent(objects: dict) -> None:
    for c in CATEGORIES:
        again = make_object(c, 1)
        ref = objects[(c, 1)]
        assert again.mesh.vertices.tobytes() == ref.mesh.vertices.tobytes()
        assert again.mesh.faces.tobytes() == ref.mesh.faces.tobytes()
        assert again.density == ref.density and again.friction == ref.friction
        other = objects[(c, 2)].mesh
        assert other.vertices.shape != ref.mesh.vertices.shape or not np.array_equal(
            other.vertices, ref.mesh.vertices
        )


def test_scale_argument() -> None:
    a = make_object("can", 3)
    b = make_object("can", 3, scale=2.0)
    assert b.scale == 2.0
    assert np.allclose(b.mesh.extents, 2 * a.mesh.extents)
    assert b.mass == pytest.approx(8 * a.mass)


@pytest.mark.parametrize(
    ("args", "name"),
    [(("teapot", 0), "category"), (("mug", -1), "seed"), (("mug", True), "seed"), (("mug", 1.5), "seed")],
)
def test_make_object_rejects_bad_input(args: tuple, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        make_object(*args)


def test_object_spec_validation() -> None:
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    spec = ObjectSpec("b", "box", "folder", box, density=1000.0)
    assert spec.mass == pytest.approx(1.0)
    spec = ObjectSpec("b", "box", "folder", box, mass=0.5)
    assert spec.density == pytest.approx(500.0)
    with pytest.raises(ValueError, match="mass"):
        ObjectSpec("b", "box", "folder", box)
    with pytest.raises(ValueError, match="source"):
        ObjectSpec("b", "box", "shop", box, density=1.0)
    with pytest.raises(ValueError, match="friction"):
        ObjectSpec("b", "box", "folder", box, density=1.0, friction=-1)


def test_mesh_helpers() -> None:
    sphere = mesh_from_sdf(lambda p: np.linalg.norm(p, axis=1) - 0.05, [-0.05] * 3, [0.05] * 3, 0.004)
    assert sphere.is_watertight and sphere.is_winding_consistent
    assert sphere.volume == pytest.approx(4 / 3 * np.pi * 0.05**3, rel=0.03)
    x, y, z = np.meshgrid(*[np.linspace(-0.1, 0.1, 41)] * 3, indexing="ij")
    torus = np.hypot(np.hypot(x, y) - 0.06, z) - 0.02  # sampled every 5 mm
    v, f = marching_tetrahedra(torus, np.full(3, -0.1), 0.005)
    ring = trimesh.Trimesh(v, f)
    assert ring.is_watertight and ring.euler_number == 0
    assert ring.volume == pytest.approx(2 * np.pi**2 * 0.06 * 0.02**2, rel=0.05)
    with pytest.raises(ValueError, match="values"):
        marching_tetrahedra(np.ones((4, 4, 4)), np.zeros(3), 0.01)
    cup = revolve_profile(
        np.array([[0, 0], [0.03, 0], [0.03, 0.1], [0.027, 0.1], [0.027, 0.003], [0, 0.003]])
    )
    assert cup.is_watertight and cup.volume > 0
    with pytest.raises(ValueError, match="profile"):
        revolve_profile(np.array([[0.01, 0], [0.03, 0], [0, 0.1]]))
    prism = extrude_polygon(np.array([[0, 0], [0.04, 0], [0.04, 0.02], [0.02, 0.01], [0, 0.02]]), 0.03)
    assert (
        prism.is_watertight
        and prism.is_winding_consistent
        and prism.volume == pytest.approx(0.04 * 0.02 * 0.03 - 0.5 * 0.04 * 0.01 * 0.03)
    )
    assert rounded_box([0.1, 0.05, 0.02], 0.005).is_watertight
    rings = np.stack(
        [
            np.stack([np.cos(np.linspace(0, 6, 8)), np.sin(np.linspace(0, 6, 8)), np.full(8, z)], 1)
            for z in (-0.5, 0.5)
        ]
    )
    assert ring_mesh(rings, (0, 0, -1), (0, 0, 1)).is_watertight


def test_split_disjoint_and_unseen_excluded() -> None:
    split = make_split(6, 2, 3, seed=7)
    assert set(split) == {"train", "val", "test"}
    sets = {k: set(v) for k, v in split.items()}
    assert all(len(sets[k]) == len(split[k]) for k in split)  # no duplicates within a split
    assert (
        not sets["train"] & sets["val"]
        and not sets["train"] & sets["test"]
        and not sets["val"] & sets["test"]
    )
    train_cats = {c for c, _ in split["train"]} | {c for c, _ in split["val"]}
    assert not train_cats & set(UNSEEN_CATEGORIES)
    assert train_cats == set(TRAIN_CATEGORIES)
    assert {c for c, _ in split["test"]} == set(TEST_CATEGORIES)
    assert len(split["train"]) == 6 * len(TRAIN_CATEGORIES) and len(split["test"]) == 3 * len(TEST_CATEGORIES)
    # seen test categories really are seen, with other instances
    seen = SplitConfig(6, 2, 3, 7).seen_test_categories
    assert set(seen) == set(TEST_CATEGORIES) - set(UNSEEN_CATEGORIES)
    assert make_split(6, 2, 3, seed=7) == split  # deterministic
    assert make_split(6, 2, 3, seed=8) != split
    # growing the training set keeps the evaluation instances and the old training instances
    bigger = make_split(10, 2, 3, seed=7)
    assert set(bigger["train"]) >= sets["train"]
    assert bigger["val"] == split["val"] and bigger["test"] == split["test"]


def test_split_config_validation() -> None:
    with pytest.raises(ValueError, match="train_categories"):
        SplitConfig(train_categories=("mug", "apple"))
    with pytest.raises(ValueError, match="test_categories"):
        SplitConfig(test_categories=("teapot",))
    with pytest.raises(ValueError, match="n_val_per_category"):
        SplitConfig(n_val_per_category=-1)
    with pytest.raises(ValueError, match="colour"):
        make_split(colour=("red",))
    custom = split_from_config(
        SplitConfig(2, 1, 1, 0, train_categories=("mug",), test_categories=("mug", "apple"))
    )
    assert [c for c, _ in custom["train"]] == ["mug", "mug"] and {c for c, _ in custom["test"]} == {
        "mug",
        "apple",
    }
