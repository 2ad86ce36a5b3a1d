# Training of the DeepGMR-style registrator (scripts/train_learned.py --model deepgmr).
# Defaults fit a 2-core CPU in 14 minutes; every key is documented in
# fusion/registration/learned/train_config.py (unknown keys are errors).
model: deepgmr
seed: 0
batch_size: 8
learning_rate: 0.002
time_budget_s: 840          # whole run, validation included
max_steps: 100000
threads: 2
val_pairs: 48
val_seed: 10000
val_every: 100
device: cpu
out_dir: runs/train/deepgmr
hparams:
  components: 16
  neighbours: 12
  width: 48
  points: 384
data:
  min_overlap: 0.6            # source keeps 60-100 % of the object
  target_crop: 0.9
  max_rotation_deg: 180.0     # any rotation (features are rotation-invariant)
  max_noise: 0.01             # sigma up to 1 % of the object size
  density_ratio: 3.0
  floor_probability: 0.6
  scene_probability: 0.35
  # clouds: [scans/site_a.laz]  # pairs cut from your own clouds too (see
  # region_points: 8000         # fusion/registration/learned/weights/README.md);
  #                             # init_weights: a model to fine-tune, e.g. deepgmr.pt (the
  #                             # committed one) or a path to your own
