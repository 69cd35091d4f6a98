# The default recipe: measured by benchmarks/convergence.py (see README, model card).
# Squared Chamfer x1000, continuous 6D rotation, per-class pose outputs, symmetry-aware
# rotation loss, cosine learning rate; batch 32. The paper's recipe: train_ycbv_paper.yaml.
# Paths are relative to the package share directory (or the source tree root).
classes: config/ycbv_classes.yaml
pose_source:
  type: file            # file: draw from the poses below; kde: fit a KDE to them
  path: data/ycbv/train_poses.npz
training:
  batch_size: 32
  learning_rate: 0.0008
  max_steps: 31250        # 1M samples; the cosine schedule spans max_steps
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
  warmup_steps: 0
  init_from: ""
  compile: false
  precision: auto       # bf16 point layer where the CPU has native bfloat16, else fp32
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
