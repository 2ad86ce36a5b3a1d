seed: 0
batch_size: 8
learning_rate: 0.001
weight_decay: 0.0
grad_clip: 1.0
max_steps: 100000
time_budget_s: 800.0
threads: 2
val_pairs: 48
val_seed: 10001
val_every: 50
device: cpu
init_weights: null
out_dir: runs/train/rpmnet
model: rpmnet
hparams:
  model: rpmnet
  neighbours: 12
  width: 48
  points: 512
  dilation: 4
  train_iterations: 2
  iterations: 4
  sinkhorn_iterations: 5
data:
  min_overlap: 0.6
  target_crop: 0.9
  max_rotation_deg: 45.0
  max_noise: 0.01
  density_ratio: 3.0
  sample_points:
  - 1500
  - 4000
  floor_probability: 0.6
  scene_probability: 0.35
  translation: 5.0
  scale_range:
  - 0.2
  - 5.0
  clouds: []
  cloud_probability: 1.0
  region_points: 20000
  cloud_max_points: 1000000
