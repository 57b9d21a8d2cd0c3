# Grasp network, compact size, variant pcf with the PCF-Layer's support points interleaved (beyond the paper
# and the authors' code: with their completion-first order the layer's balls keep almost only completion
# points; models/config.py, PCFLayerConfig.support_order), otherwise exactly v2s_compact_pcf (issue 16).
# pcfgrasp train grasp v2s_compact_pcf_interleaved --data data/grasp_v2 [--resume]
stage: grasp
model: {preset: compact, variant: pcf, first_layer: {support_order: interleaved}}
out: runs/v2s_compact_pcf_interleaved
completion_checkpoint: checkpoints/v2_completion_compact.safetensors   # the PCN retrained on data v2 (config v2_completion_compact), committed
batch_size: 8             # views per step and process
epochs: 6                 # the horizon of the cosine; validation precision@10 decides when to stop (issue 16)
lr: 5.0e-4                # 5x the paper's 1e-4: from scratch in a CPU budget (rounds 2-3 trained at 5e-4)
weight_decay: 5.0e-4
schedule: {name: cosine, warmup_steps: 500, min_lr_ratio: 0.01}
clip_grad_norm: 5.0
bf16: true                # 2x fp32 per core on AVX-512/AMX CPUs (docs/measurements.md, "bf16 gradients against fp32 ones"); --no-bf16 elsewhere
compile: false            # torch.compile of the grouped MLPs: slower than eager on the 2-core CPU (docs/measurements.md: a training step's time)
seed: 0
workers: 0                # in-process loading: one core per run on the 2-core CPU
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
  width_loss: ce          # softmax cross-entropy over the ten width bins: the BCE of Contact-GraspNet collapsed the head to 4 bins (MODEL_CARD, v2b / v2c)
  topk: 512               # the authors' config (the paper's text says 108)
metrics:
  top_k: 10               # precision: share of the 10 best-scored grasps per view that match a label grasp
  score_threshold: 0.5    # coverage: share of label grasps matched by a grasp scored above this
  max_distance: 0.02      # metres
  max_angle_deg: 30.0
val_every: 1
best_metric: precision   # validation precision@10 (max): what the issue converges on
val_every_steps: 500
val_max_batches: 40       # 320 val views
log_every: 10
checkpoint_every: 500
