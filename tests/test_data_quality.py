"""The pad-ray grasp quality against analytic cases (boxes, spheres) and the real ACRONYM labels."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from pcfgrasp.data.quality import PadRayConfig, pad_ray_quality
from pcfgrasp.gripper import PANDA


def _pinch(offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(1, 4, 4): the pad-centre line through ``offset`` (mesh frame), closing along x, approach +z."""
    T = np.eye(4)
    T[:3, 3] = np.asarray(offset) - PANDA.gripper_depth * np.array([0.0, 0.0, 1.0])
    return T[None]


def test_box_pinched_across_parallel_faces_holds_at_low_friction() -> None:
    box = trimesh.creation.box((0.03, 0.05, 0.05))
    for mu in (1.0, 0.05):  # parallel faces need no friction at all
        q = pad_ray_quality(box, _pinch(), PadRayConfig(friction=mu))
        assert q.success[0] and q.touch.all()
        assert q.width[0] == pytest.approx(0.03, abs=1e-9)
        assert q.friction[0] == pytest.approx(0.0, abs=1e-9)
        # 6 of the 9 ray rows reach the 5 cm high faces: the pads lie flat on 6/9 of their rays
        assert q.area[0] == pytest.approx(6 / 9)
        assert q.quality[0] == pytest.approx(1.0 - 0.5 * (1 - 6 / 9) * 0.03 / 0.08)
        assert np.allclose(q.contacts[0, :, 0], [-0.015, 0.015], atol=1e-9)  # on the two faces
    # an off-centre box is pushed by the coupled fingers: the same closing width
    q = pad_ray_quality(box, _pinch((0.01, 0.0, 0.0)))
    assert q.width[0] == pytest.approx(0.03, abs=1e-9) and q.success[0]


def test_wide_curved_body_pays_for_its_width_flat_faces_hold() -> None:
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.035)
    ball = pad_ray_quality(sphere, _pinch())
    assert ball.width[0] == pytest.approx(0.07, abs=2e-4) and ball.area[0] < 0.4
    # the default charges half the width penalty (PyBullet and a real Panda hold a 7 cm ball) ...
    assert ball.success[0]
    assert ball.quality[0] == pytest.approx(1 - 0.5 * (1 - ball.area[0]) * ball.width[0] / 0.08
                                            - 0.1 * ball.friction[0], abs=1e-9)
    # ... the whole penalty (the fit to FleX's labels) fails it, and a ball wider still fails by clearance
    assert not pad_ray_quality(sphere, _pinch(), PadRayConfig(width_weight=1.0)).success[0]
    wider = pad_ray_quality(trimesh.creation.icosphere(subdivisions=5, radius=0.0365), _pinch())
    assert wider.width[0] > 0.07 and not wider.success[0] and wider.quality[0] < 0
    # pads flat on a 7 cm box's parallel faces hold it (every ray of both pads touches)
    box = pad_ray_quality(trimesh.creation.box((0.07, 0.05, 0.12)), _pinch())
    assert box.width[0] == pytest.approx(0.07, abs=1e-9) and box.area[0] == 1.0 and box.success[0]


def test_sphere_pinched_off_centre_fails_centred_holds() -> None:
    r = 0.015
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=r)
    centred = pad_ray_quality(sphere, _pinch())
    assert centred.success[0] and centred.friction[0] < 0.15
    assert centred.width[0] == pytest.approx(2 * r, abs=2e-4)
    # beside the finger (its rays end at |y| = 8 mm): the pad edge meets the surface at ~42 degrees
    side = pad_ray_quality(sphere, _pinch((0.0, -0.018, 0.0)))
    # beyond the finger tip: the tip row meets the lower half of the ball
    tip = pad_ray_quality(sphere, _pinch((0.0, 0.0, -0.014)))
    for q in (side, tip):
        assert q.touch.all() and q.friction[0] > 1.0 and not q.success[0] and q.quality[0] < 0


def test_nothing_between_the_fingers() -> None:
    box = trimesh.creation.box((0.03, 0.03, 0.03))
    q = pad_ray_quality(box, _pinch((0.0, 0.3, 0.0)))  # 30 cm beside the box
    assert not q.touch.any() and not q.success[0] and q.quality[0] == -1.0
    assert math.isnan(q.width[0]) and math.isinf(q.friction[0]) and np.isnan(q.contacts).all()
    empty = pad_ray_quality(box, np.zeros((0, 4, 4)))
    assert empty.quality.shape == (0,) and empty.contacts.shape == (0, 2, 3)


def test_bad_arguments_are_named() -> None:
    box = trimesh.creation.box((0.03, 0.03, 0.03))
    with pytest.raises(ValueError, match=r"^mesh:"):
        pad_ray_quality("box", _pinch())
    with pytest.raises(ValueError, match=r"^transforms:"):
        pad_ray_quality(box, np.eye(4))
    with pytest.raises(ValueError, match=r"^config:"):
        pad_ray_quality(box, _pinch(), config={"rows": 3})
    with pytest.raises(ValueError, match=r"^rows:"):
        PadRayConfig(rows=1)
    with pytest.raises(ValueError, match=r"^friction:"):
        PadRayConfig(friction=0.0)
    with pytest.raises(ValueError, match=r"^z_margin_joint:"):
        PadRayConfig(z_margin_joint=0.06).pad_points()


def test_agrees_with_flex_labels_better_than_chance(acronym_dir) -> None:
    from pcfgrasp.data.acronym import read_acronym
    from pcfgrasp.evaluation.labeller_agreement import agreement_metrics, roc_auc

    for h5 in sorted((acronym_dir / "examples" / "grasps").glob("*.h5")):
        obj = read_acronym(h5)
        q = pad_ray_quality(obj.mesh, obj.transforms)
        m = agreement_metrics(q.success, obj.success)
        # the bar: balanced accuracy >= 0.70 and an AUC above the physics labeller's (<= 0.63)
        assert m["balanced_accuracy"] >= 0.70, (h5.name, m)
        assert roc_auc(q.quality, obj.success) > 0.75, h5.name
