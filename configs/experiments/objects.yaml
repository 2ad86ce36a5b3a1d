# Several object types (benches of different lengths, a statue-like shape, a large 6 m object
# in a longer hall) × 3 repetitions (seeds 100, 101, 102), each the whole chain from its photos
# (chain.yaml): the registration found with no hint, the objects measured on the fused cloud.
#   .venv/bin/python scripts/run_experiments.py configs/experiments/objects.yaml
#   .venv/bin/python scripts/aggregate_report.py configs/experiments/objects.yaml
name: objects
base: chain.yaml
out: runs/experiments/objects
repetitions: 3
seed: 100
parallel: 1
scenes:
  bench_1_5m:
    stages.scene.scene.objects:
      - {name: bench, type: bench, size: [1.5, 0.4, 0.45], position: [-2.0, 1.5], yaw_deg: 12}
    stages.scene.scene.target_object: bench
  bench_3m:
    stages.scene.scene.objects:
      - {name: bench, type: bench, size: [3.0, 0.45, 0.45], position: [-1.5, 2.0], yaw_deg: -7}
    stages.scene.scene.target_object: bench
  statue:
    stages.scene.scene.objects:
      - {name: statue, type: statue, size: [0.8, 0.6, 1.8], position: [1.0, -0.5], yaw_deg: 30}
    stages.scene.scene.target_object: statue
  large_6m:
    stages.scene.scene.building: {length: 16.0, width: 9.0, yaw_deg: 23.0}
    stages.scene.scene.objects:
      - {name: plinth, type: box, size: [6.0, 1.2, 1.0], position: [0.0, 1.5], yaw_deg: 5}
    stages.scene.scene.target_object: plinth
variants:
  default: {}
