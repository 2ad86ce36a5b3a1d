seed: 0
batch_size: 8
learning_rate: 0.002
weight_decay: 0.0
grad_clip: 1.0
max_steps: 100000
time_budget_s: 840.0
threads: 2
val_pairs: 48
val_seed: 10000
val_every: 100
device: cpu
out_dir: runs/train/deepgmr
model: deepgmr
hparams:
  model: deepgmr
  components: 16
  neighbours: 12
  width: 48
  points: 384
data:
  min_overlap: 0.6
  target_crop: 0.9
  max_rotation_deg: 180.0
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
