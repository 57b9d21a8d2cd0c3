"""The weights shipped in the package: present, small, loadable with no download, and usable end to end."""

from __future__ import annotations

import numpy as np
import pytest

from pcfgrasp.inference.config import PlannerConfig
from pcfgrasp.inference.planner import GraspPlanner
from pcfgrasp.models import read_config
from pcfgrasp.models.pretrained import weights_dir

SHIPPED = {"default": "pcf", "compact_pointnet": "pointnet", "compact_on_completion": "on_completion",
           "v2ft": "pcf", "round3": "pcf", "round3_pointnet": "pointnet", "v2c": "pcf",
           "v2c_pointnet": "pointnet"}


@pytest.fixture(autouse=True)
def _package_weights(monkeypatch):
    monkeypatch.delenv("PCFGRASP_WEIGHTS_DIR", raising=False)


def test_shipped_files_fit_the_budget():
    root = weights_dir()
    total = sum(p.stat().st_size for p in root.glob("*.safetensors"))
    assert total <= 20e6
    for name, variant in SHIPPED.items():
        cfg = read_config(root / f"{name}_grasp.safetensors")
        assert cfg.variant == variant and cfg.size == "compact"
    assert (root / "MODEL_CARD.md").is_file()


@pytest.mark.parametrize("new, old", [("default", "round3")])
def test_width_refits_change_only_the_width_heads(new, old):
    """``default`` is the round-3 network with its width head refitted on data v2 and a local width head
    added (model card): every other tensor is the same."""
    from safetensors.numpy import load_file

    a = load_file(weights_dir() / f"{new}_grasp.safetensors")
    b = load_file(weights_dir() / f"{old}_grasp.safetensors")
    assert set(b) <= set(a)
    added = set(a) - set(b)
    assert added and all(k.startswith("local_width.") for k in added)
    changed = {k for k in b if not np.array_equal(a[k], b[k])}
    assert changed and all(k.startswith("heads.width.") for k in changed)
    cfg = read_config(weights_dir() / f"{new}_grasp.safetensors")
    assert cfg.width_head == "local" and cfg.local_width_points == 512


@pytest.mark.parametrize("name", list(SHIPPED))
def test_pretrained_plans_on_a_rendered_view(name):
    from pcfgrasp.inference.demo import demo_scene

    scene = demo_scene("box", seed=1)
    planner = GraspPlanner.from_pretrained(name, device="cpu", config=PlannerConfig(collision=False))
    res = planner.plan(scene.observation)
    assert planner.trained and len(res) > 0
    assert np.isfinite(res.poses).all() and np.all((res.scores >= 0) & (res.scores <= 1))
    R = res.poses[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-4)
    # the grasp contacts are network points (the view's, or the completion's for on_completion), camera frame
    pts = res.points if res.completion is None else np.concatenate([res.points, res.completion])
    d = np.linalg.norm(res.contacts[:, None] - pts[None], axis=2).min(axis=1)
    assert d.max() < 1e-6
    assert (res.completion is None) == (SHIPPED[name] == "pointnet")
