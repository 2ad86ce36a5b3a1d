# Training of the RPM-Net-style registrator (scripts/train_learned.py --model rpmnet).
# Defaults fit a 2-core CPU in 13.5 minutes; every key is documented in
# fusion/registration/learned/train_config.py (unknown keys are errors).
model: rpmnet
seed: 0
batch_size: 8
learning_rate: 0.001
time_budget_s: 800
max_steps: 100000
threads: 2
val_pairs: 48
val_seed: 10001
val_every: 50
device: cpu
out_dir: runs/train/rpmnet
hparams:
  neighbours: 12
  width: 48
  points: 512
  inference_points: 1024      # at inference: denser matches (4.11° -> 3.29° on the benchmark)
  inference_sampling: even    # at inference: spatially even points along the input axes
  dilation: 4                 # neighbourhoods: every 4th of the 48 nearest
  train_iterations: 2
  iterations: 3               # at inference: 3 keep 1,024-point pairs under 50 ms
  sinkhorn_iterations: 5
data:
  min_overlap: 0.6
  target_crop: 0.9
  max_rotation_deg: 45.0      # RPM-Net's regime: a fine / moderate-rotation registrator
  max_noise: 0.01
  density_ratio: 3.0
  floor_probability: 0.6
  scene_probability: 0.35
  # clouds: [scans/site_a.laz]  # pairs cut from your own clouds too (see
  # region_points: 8000         # fusion/registration/learned/weights/README.md);
  #                             # init_weights: a model to fine-tune, e.g. rpmnet.pt (the
  #                             # committed one) or a path to your own
