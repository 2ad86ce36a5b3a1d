# 2 scenes × 2 variants × 3 repetitions (12 runs, a few minutes): the experiment machinery
# end to end. The full object-type experiment is objects.yaml.
name: quick
base: base.yaml
out: runs/experiments/quick
repetitions: 3
seed: 100
parallel: 1
scenes:
  bench_1_5m:
    stages.scene.scene.objects:
      - {name: bench, type: bench, size: [1.5, 0.4, 0.45], position: [-2.0, 1.5], yaw_deg: 12}
    stages.scene.scene.target_object: bench
  statue:
    stages.scene.scene.objects:
      - {name: statue, type: statue, size: [0.8, 0.6, 1.8], position: [1.0, -0.5], yaw_deg: 30}
    stages.scene.scene.target_object: statue
variants:
  default: {}
  small_cells:
    stages.align.cell_voxels: 16
