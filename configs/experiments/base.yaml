# Base run of the experiments: a synthetic scene (LiDAR only needs few photos), axis alignment
# and metrics with the object sizes measured from the aligned LiDAR against the truth.
name: experiment
seed: 0
executor: {type: local, workers: 2}
stages:
  scene:
    type: synth
    scene:
      building: {yaw_deg: 23.0}
      lidar: {format: las, angular_resolution_deg: 0.3}
      photos: {count: 2, width: 160, height: 120, supersample: 1}
      photo_cloud: {points: 20000}
  align:
    type: align_axes
  metrics:
    type: metrics
    k: 50
    max_points: 200000
    inputs: {cloud: align.lidar, truth: scene.truth}
