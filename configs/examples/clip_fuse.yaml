# Clip and fuse on a small synthetic scene, using the scene's *truth* transform instead of a
# registration: a truth.json given as `registration` maps the photo frame into the LiDAR file's
# frame (T_lidar_photo plus lidar_offset), and given as `cameras` it supplies the true camera
# poses and the photos. With a real run use register.registration and sfm.cameras instead.
# Run: fusion run configs/examples/clip_fuse.yaml --out runs/clip_fuse
name: clip_fuse
seed: 3
executor: {type: local, workers: 2, max_in_flight: 4}
stages:
  scene:
    type: synth
    scene:
      lidar: {format: las, angular_resolution_deg: 0.3, rgb: false}
      photos: {count: 8, width: 320, height: 240}
      photo_cloud: {points: 60000}
  clip:
    type: clip
    inputs:
      cloud: scene.lidar
      reference: scene.photo_cloud
      registration: scene.truth
      cameras: scene.truth
    map_reference: true        # the synthetic photo cloud is in the photo frame
    method: {type: convex_hull, margin_m: 0.0}
  fuse:
    type: fuse
    inputs:
      lidar: clip.clipped
      photo: clip.reference_clipped
      cameras: scene.truth     # true poses + photos: projection colouring
    voxel_size_m: 0.01
    coarse_factor: 2
    lidar_weight: 1.0
    photo_weight: 0.5
    colour: {method: auto}
  metrics:
    type: metrics
    inputs: {cloud: fuse.fused}
  report:
    type: report
    inputs: {cloud: fuse.fused}
