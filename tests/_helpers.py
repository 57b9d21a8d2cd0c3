"""Helpers shared by the test modules (``from _helpers import ...``); not a test module, so pytest does not
collect it: tiny networks and data sets of the training tests and the one-torch-thread limit."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import torch

from pcfgrasp.models.config import CompletionConfig, GraspNetConfig, PCFLayerConfig, SetAbstractionConfig
from pcfgrasp.training.config import AugmentConfig, TrainConfig
from pcfgrasp.training.dataset import make_synthetic_dataset

TINY_POINTS = 128
TINY_COMPLETION = 256


@contextlib.contextmanager
def one_thread() -> Iterator[None]:
    """Run torch on one intra-op thread, restoring the old count after: tiny networks are many times faster so
    on a busy 2-core machine (two OpenMP threads wait on each other). ``conftest.py`` holds it for the whole
    session."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def tiny_completion() -> CompletionConfig:
    """A PCN with a few thousand parameters (128 points out)."""
    return CompletionConfig(num_coarse=TINY_POINTS, encoder1=(16, 32), encoder2=(32, 64), decoder=(64,))


def tiny_grasp(variant: str = "pcf") -> GraspNetConfig:
    """A grasp network for 128-point clouds with every width tiny."""
    return GraspNetConfig(
        variant=variant,
        size="custom",
        num_points=TINY_POINTS,
        completion=tiny_completion(),
        first_layer=PCFLayerConfig(radii=(0.02, 0.04), nsamples=(8, 16), mlps=((8,), (16,))),
        sa2=SetAbstractionConfig(npoint=32, radii=(0.04,), nsamples=(8,), mlps=((16,),)),
        sa3=SetAbstractionConfig(npoint=8, radii=(0.08,), nsamples=(8,), mlps=((16,),)),
        sa4=(32,),
        fp3=(16,),
        fp2=(16,),
        fp1=(16,),
        head_width=16,
    )


def tiny_data(root: Path, train: int = 3, val: int = 1, views: int = 4, seed: int = 0) -> Path:
    """A synthetic data set of boxes: ``train`` / ``val`` objects with ``views`` views each."""
    return make_synthetic_dataset(
        root,
        {"train": train, "val": val},
        views_per_object=views,
        num_points=TINY_POINTS,
        num_completion=TINY_COMPLETION,
        grasps_per_object=32,
        seed=seed,
    )


def tiny_config(stage: str, data: Path, out: Path, **overrides) -> TrainConfig:
    """A fast training config of a tiny network (no progress bar, TensorBoard off)."""
    model = tiny_completion() if stage == "completion" else tiny_grasp(overrides.pop("variant", "pcf"))
    base = dict(
        stage=stage,
        model=model,
        name=f"tiny_{stage}",
        data=str(data),
        out=str(out),
        batch_size=4,
        epochs=2,
        workers=0,
        progress=False,
        tensorboard=False,
        plot=False,
        log_every=1,
        label_radius=0.005,
        augment=AugmentConfig(rotation_deg=10.0),
    )
    base.update(overrides)
    return TrainConfig(**base)
