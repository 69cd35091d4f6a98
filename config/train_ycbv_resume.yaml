# Resume recipe of the bundled model: config/train_ycbv.yaml continued from the weights
# in models/ycbv_default (model.safetensors + config.json carry the step and sample counters).
# python -m cloudaae_ros train --config config/train_ycbv_resume.yaml --output runs/ycbv
# The campaign (issue 30) goes on from its own state instead: --init-from models/ycbv_campaign
# (see docs/training.md). A checkpoint replaces the bundled weights (python -m cloudaae_ros
# export --checkpoint runs/ycbv --output models/ycbv_default) only when it beats them on the
# real frames and the rendered test set (python -m benchmarks.campaign).
# Paths are relative to the package share directory (or the source tree root).
classes: config/ycbv_classes.yaml
pose_source:
  type: file            # file: draw from the poses below; kde: fit a KDE to them
  path: data/ycbv/train_poses.npz
training:
  batch_size: 32
  learning_rate: 0.0004   # half the recipe's peak: a gentler restart from the bundled weights
  max_steps: 120000      # cosine horizon of stage 7 (stage 6: 88,000); the counters continue
  checkpoint_every: 100
  keep_last: 3
  seed: 0
  workers: 1
  prefetch: 4
  device: auto
  log_every: 10
  early_stopping: false
  epoch_samples: 80000
  min_improvement: 0.1
  patience: 1
  warmup_steps: 100      # Adam restarts empty at the bundled step: ramp up over 100 steps
  init_from: models/ycbv_default   # continue the bundled model (counters continue; Adam restarts)
  compile: false
  precision: auto       # bf16 point layer where the CPU has native bfloat16 (benchmarks/precision.py)
  threads: 0            # 0: one per core not taken by a synthesis worker
  lr_schedule: cosine
  lr_final: 0.05
synthesis:
  n_points: 256
  n_target: 1024
  num_occluders: 2
  occluder_points: 200
  occluder_sigma: 0.01
  z_near: 0.5
  fov_deg: 45.0
  aspect: 1.2888889
  noise_sigma: 0.0013
network:
  n_points: 256
  n_target: 1024
  k: 10
  latent_size: 1024
  rotation: 6d
  class_heads: true
loss:
  w_chamfer: 1000.0
  w_translation: 10.0
  w_rotation: 1.0
  squared_chamfer: true
  rotation_loss: symmetric
