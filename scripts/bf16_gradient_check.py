"""Compare a grasp network's bf16 training gradients with its fp32 ones at a checkpoint.

For each of the first N training batches of an epoch (the same weights, batch and dropout masks), prints
the cosine similarity of the bf16-autocast gradient with the fp32 gradient over all trained weights, the
error's norm relative to the gradient's, and the cosine of the fp32 gradients of different batches (the
batch noise the error is to be compared with). Nothing is trained or written outside ``--work``.

    python scripts/bf16_gradient_check.py v2s_compact_pcf runs/v2s_compact_pcf/best --data data/grasp_v2 \\
        --completion-checkpoint checkpoints/v2_completion_compact.safetensors
"""

from __future__ import annotations

import argparse
import itertools
import tempfile

import torch

from pcfgrasp.training.config import load_train_config
from pcfgrasp.training.trainer import Trainer


def _gradient(trainer: Trainer, batch, seed: int) -> tuple[torch.Tensor, float]:
    """All trained weights' gradient of the training loss on ``batch``, flattened (float32), and the loss."""
    trainer.model.train()
    torch.manual_seed(seed)
    out = trainer._forward(trainer.model, batch)
    losses = trainer.stage.losses(out, batch)
    trainer.optimizer.zero_grad(set_to_none=True)
    losses["total"].backward()
    grads = [p.grad.detach().flatten().float() for p in trainer.params if p.grad is not None]
    return torch.cat(grads), float(losses["total"].detach())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", help="training config (name or YAML) of the network")
    ap.add_argument("checkpoint", help="the weights to measure at (run, checkpoint or .safetensors)")
    ap.add_argument("--data", required=True, help="data directory")
    ap.add_argument("--completion-checkpoint", default=None, help="frozen completion weights (pcf variants)")
    ap.add_argument("--batches", type=int, default=3, help="training batches (default 3)")
    ap.add_argument("--epoch", type=int, default=3, help="whose batch order to take (default 3)")
    ap.add_argument("--work", default=None, help="scratch folder for the two trainers (default: a temp dir)")
    args = ap.parse_args()
    if args.batches < 1:
        ap.error("--batches: expected a positive number")
    overrides = dict(data=args.data, init_from=args.checkpoint, workers=0, progress=False, tensorboard=False,
                     plot=False, stop_on_signal=False)
    if args.completion_checkpoint is not None:
        overrides["completion_checkpoint"] = args.completion_checkpoint
    base = load_train_config(args.config).replace(**overrides)
    with tempfile.TemporaryDirectory(dir=args.work) as work:
        trainers = {bf: Trainer(base.replace(bf16=bf, out=f"{work}/bf16_{bf}")) for bf in (False, True)}
        t32 = trainers[False]
        batches = list(itertools.islice(t32._loader(t32.train_samples, t32._train_sampler(args.epoch, 0)),
                                        args.batches))
        cos = torch.nn.functional.cosine_similarity
        fp32 = []
        for i, batch in enumerate(batches):
            g32, l32 = _gradient(trainers[False], batch, 1000 + i)
            g16, l16 = _gradient(trainers[True], batch, 1000 + i)
            fp32.append(g32)
            c, e = float(cos(g32, g16, 0)), float((g32 - g16).norm() / g32.norm())
            print(f"batch {i}: loss fp32 {l32:.4f} bf16 {l16:.4f}; cos(fp32, bf16) {c:.3f}; "
                  f"|error| / |gradient| {e:.2f}")
        for i, j in itertools.combinations(range(len(fp32)), 2):
            print(f"cos(fp32 batch {i}, fp32 batch {j}) {float(cos(fp32[i], fp32[j], 0)):.3f}")


if __name__ == "__main__":
    main()
