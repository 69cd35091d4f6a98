# Ablation recipe for benchmarks/convergence.py (batch 32 in all of them; see README).
# Paths are relative to the package share directory (or the source tree root).
classes: config/ycbv_classes.yaml
pose_source:
  type: file            # file: draw from the poses below; kde: fit a KDE to them
  path: data/ycbv/train_poses.npz
training:
  batch_size: 32
  learning_rate: 0.0008
  max_steps: 100000
  checkpoint_every: 200
  keep_last: 3
  seed: 0
  workers: 1
  prefetch: 4
  device: auto
  log_every: 10
  early_stopping: false   # the paper's rule; max_steps stays a cap
  epoch_samples: 80000
  min_improvement: 0.1
  patience: 1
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
loss:
  w_chamfer: 1000.0
  w_translation: 10.0
  w_rotation: 1.0
  squared_chamfer: false
