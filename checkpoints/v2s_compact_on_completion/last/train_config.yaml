stage: grasp
model:
  variant: on_completion
  size: compact
  num_points: 1024
  completion:
    backend: pcn
    num_coarse: 1024
    encoder1:
    - 64
    - 128
    encoder2:
    - 256
    - 512
    decoder:
    - 512
    - 512
    folding:
    - 256
    - 256
    grid_half_extent: 0.1
  first_layer:
    radii:
    - 0.04
    - 0.08
    - 0.16
    nsamples:
    - 32
    - 32
    - 64
    mlps:
    - - 16
      - 16
      - 32
    - - 32
      - 32
      - 64
    - - 32
      - 48
      - 64
    support_order: completion_first
  sa2:
    npoint: 512
    radii:
    - 0.04
    - 0.08
    - 0.16
    nsamples:
    - 32
    - 32
    - 64
    mlps:
    - - 32
      - 32
      - 64
    - - 64
      - 64
      - 128
    - - 64
      - 64
      - 128
  sa3:
    npoint: 128
    radii:
    - 0.08
    - 0.16
    - 0.32
    nsamples:
    - 32
    - 32
    - 64
    mlps:
    - - 32
      - 32
      - 64
    - - 64
      - 64
      - 128
    - - 64
      - 64
      - 128
  sa4:
  - 128
  - 256
  - 512
  fp3:
  - 128
  - 128
  fp2:
  - 128
  - 64
  fp1:
  - 64
  - 64
  - 64
  head_width: 64
  direction_dropout: 0.3
  score_dropout: 0.5
  width_dropout: 0.0
  width_head: features
  local_width_hidden: 256
  local_width_closing_step: 0.01
  local_width_points: 512
  fps_mode: exact
  pregroup: true
  completion_checkpoint: checkpoints/v2_completion_compact.safetensors
name: v2s_compact_on_completion
data: data/grasp_v2
out: runs/v2s_compact_on_completion
completion_checkpoint: checkpoints/v2_completion_compact.safetensors
init_from: null
batch_size: 8
val_batch_size: null
epochs: 6
max_steps: null
max_minutes: 36.0
lr: 0.0005
finetune_lr: null
weight_decay: 0.0005
betas:
- 0.9
- 0.999
schedule:
  name: cosine
  warmup_steps: 500
  min_lr_ratio: 0.01
  step_epochs: 50
  gamma: 0.7
clip_grad_norm: 5.0
bf16: true
compile: false
seed: 0
workers: 0
shard_group: 4
augment:
  enabled: true
  rotation_deg: 15.0
  jitter_sigma: 0.001
  jitter_clip: 0.005
  dropout_prob: 0.5
  dropout_max: 0.2
label_radius: 0.005
label_table_free: false
loss:
  score_weight: 1.0
  width_weight: 1.0
  adds_weight: 10.0
  adds_gt2pred_weight: 0.0
  baseline_weight: 1.0
  approach_weight: 1.0
  topk: 512
  min_positive_divisor: 1.0
  width_bin_weights:
  - 0.16652107
  - 0.21488856
  - 0.37031708
  - 0.55618503
  - 0.75124664
  - 0.93943357
  - 1.07824539
  - 1.19423112
  - 1.55731375
  - 3.17161779
  width_loss: ce
metrics:
  top_k: 10
  score_threshold: 0.5
  max_distance: 0.02
  max_angle_deg: 30.0
val_every: 1
val_every_steps: 500
val_max_batches: 40
best_metric: precision
best_mode: max
log_every: 10
checkpoint_every: 500
tensorboard: true
progress: false
plot: true
stop_on_signal: true
