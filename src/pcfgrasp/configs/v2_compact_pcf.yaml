# Grasp network, compact size, variant pcf, for data v2 (labels in context, every resting pose labelled).
# pcfgrasp train grasp v2_compact_pcf --data data/grasp_v2 (--init-from the shipped weights to fine-tune)
stage: grasp
model: {preset: compact, variant: pcf}
out: runs/v2_compact_pcf
completion_checkpoint: runs/completion_compact   # completion run directory (its best/ checkpoint is loaded and frozen)
batch_size: 8             # views per step and process
epochs: 100               # the paper
lr: 1.0e-4                # AdamW as the paper
weight_decay: 5.0e-4
schedule: {name: cosine, warmup_steps: 200, min_lr_ratio: 0.01}
clip_grad_norm: 5.0
bf16: false               # CPUs without native bf16 would refuse it; pass --bf16 where supported (2x on the CPU)
compile: false            # torch.compile of the grouped MLPs: slower than eager on the 2-core CPU (docs/measurements.md: a training step's time)
seed: 0
workers: 2
shard_group: 4
augment:
  enabled: true
  rotation_deg: 15.0      # camera roll about the optical axis (labels rotate with it)
  jitter_sigma: 0.001     # metres, input points only
  jitter_clip: 0.005
  dropout_prob: 0.5
  dropout_max: 0.2        # share of points replaced by duplicates of kept ones
label_radius: 0.005       # positive-label radius, metres (Contact-GraspNet; the paper 0.002: too few positives with our sparser labels)
label_table_free: false   # v2 labels are made in context (free of the table for their pose): no filter needed
loss:                     # Contact-GraspNet's weights (kept by the paper)
  score_weight: 1.0
  width_weight: 1.0
  adds_weight: 10.0
  adds_gt2pred_weight: 0.0
  baseline_weight: 1.0
  approach_weight: 1.0
  topk: 512               # the authors' config (the paper's text says 108)
metrics:
  top_k: 10               # precision: share of the 10 best-scored grasps per view that match a label grasp
  score_threshold: 0.5    # coverage: share of label grasps matched by a grasp scored above this
  max_distance: 0.02      # metres
  max_angle_deg: 30.0
val_every: 1
best_metric: loss_total   # total validation loss (min); precision / coverage are logged too
log_every: 10
checkpoint_every: 500
