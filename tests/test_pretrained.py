"""The weights shipped in the package: present, small, loadable with no download, and usable end to end."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pcfgrasp.inference.config import PlannerConfig
from pcfgrasp.inference.planner import GraspPlanner
from pcfgrasp.models import read_config
from pcfgrasp.models.pretrained import weights_dir

SHIPPED = {"default": "pcf", "compact_pointnet": "pointnet", "compact_on_completion": "on_completion"}
#: The committed training runs the shipped networks come from (not part of the installed package).
CHECKPOINTS = Path(__file__).resolve().parent.parent / "checkpoints"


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


def _rounded_equal(shipped: dict, source: dict, keys) -> list[str]:
    """The keys whose shipped (float16) tensor is not the source tensor rounded to the shipped type."""
    return [k for k in keys if not np.array_equal(shipped[k], source[k].astype(shipped[k].dtype))]


@pytest.mark.parametrize(
    "name, run",
    [("default", "v2s_compact_pcf_interleaved/last"), ("compact_pointnet", None)],
)
def test_shipped_networks_are_their_training_runs(name, run):
    """Both carry a local width head (``refit-width --head local``, model card). ``default`` is the v2s pcf
    run's step-13,506 network: every tensor but the ``local_width.*`` ones is its committed checkpoint's,
    rounded to float16 (``compact_pointnet``'s step-9,000 checkpoint is not committed)."""
    from safetensors.numpy import load_file

    a = load_file(weights_dir() / f"{name}_grasp.safetensors")
    cfg = read_config(weights_dir() / f"{name}_grasp.safetensors")
    assert cfg.width_head == "local" and cfg.local_width_points == 512
    assert any(k.startswith("local_width.") for k in a)
    if run is None:
        return
    src = CHECKPOINTS / run / "model.safetensors"
    if not src.is_file():
        pytest.skip(f"{src} is not in this checkout")
    b = load_file(src)
    own = {k for k in a if not k.startswith("local_width.")}
    assert own <= set(b)
    assert _rounded_equal(a, b, own) == []


def test_default_completion_is_the_v2_completion_network():
    """``default`` runs the compact PCN retrained on data v2 (float16); ``compact_on_completion`` keeps the
    completion network it was trained with, as its own file."""
    from safetensors.numpy import load_file

    from pcfgrasp.models.pretrained import pretrained_files

    assert pretrained_files("default")[1] == weights_dir() / "default_completion.safetensors"
    own = pretrained_files("compact_on_completion")[1]
    assert own == weights_dir() / "compact_on_completion_completion.safetensors"
    src = CHECKPOINTS / "v2_completion_compact.safetensors"
    if not src.is_file():
        pytest.skip(f"{src} is not in this checkout")
    a = load_file(weights_dir() / "default_completion.safetensors")
    b = load_file(src)
    assert set(a) == set(b) and _rounded_equal(a, b, a) == []
    old = load_file(own)
    assert set(old) == set(a)
    assert not all(np.array_equal(x, old[k].astype(x.dtype)) for k, x in a.items())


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
