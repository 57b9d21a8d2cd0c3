# PCN coarse decoder, compact size, trained on data v2's views (576 training objects, 27,632 views):
# the completion network of the v2s_compact_pcf / v2s_compact_on_completion runs (issue 16).
# pcfgrasp train completion v2_completion_compact --data data/grasp_v2 --init-from src/pcfgrasp/weights/default_completion.safetensors
stage: completion
model: {preset: compact, backend: pcn}
out: runs/v2_completion_compact
batch_size: 32
epochs: 4                 # v2 epochs, on top of the 6 data-v1 epochs of default_completion (twice its views)
lr: 1.0e-4                # AdamW as the paper
finetune_lr: 1.0e-4       # with --init-from: the paper's rate, not lr / 10 (the Chamfer loss takes a warm restart well)
weight_decay: 5.0e-4
schedule: {name: cosine, warmup_steps: 200, min_lr_ratio: 0.01}
clip_grad_norm: 5.0
bf16: true                # 2x fp32 per core on AVX-512/AMX CPUs; --no-bf16 elsewhere
seed: 0
workers: 0                # in-process loading: one core per run on the 2-core CPU
shard_group: 4
augment:
  enabled: true
  rotation_deg: 15.0      # camera roll about the optical axis
  jitter_sigma: 0.001     # metres, input points only
  jitter_clip: 0.005
  dropout_prob: 0.5
  dropout_max: 0.2        # share of points replaced by duplicates of kept ones
val_every: 1
val_every_steps: 300      # and every 300 steps (an epoch is 864 steps)
val_max_batches: 20       # 640 val views
best_metric: chamfer_l1   # L1 Chamfer distance on the val split, metres
log_every: 10
checkpoint_every: 300
