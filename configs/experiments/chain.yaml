# Base run of the object experiments: the whole chain from photos, as a user runs it. A
# synthetic scene (its LiDAR and its 24 photos of the target object), SfM and dense stereo on
# the photos, the axis alignment of the scan, the registration of the dense cloud onto it with
# no hint (gravity from the cameras), clipping, fusion with colour by projection, and the
# metrics: the registration against the truth, and each object measured on the fused cloud.
name: chain
seed: 0
executor: {type: local, workers: 2}
stages:
  scene:
    type: synth
    scene:
      building: {yaw_deg: 23.0}
      lidar: {format: laz, angular_resolution_deg: 0.3}
      photos: {count: 24, width: 640, height: 480}   # the demo's 24 photos, at 640 × 480
      photo_cloud: {points: 20000}
  sfm:
    type: sfm
    inputs: {photos: scene.photos}
    max_num_features: 4096
    affine_shape: false
  dense:
    type: dense
    inputs: {sfm_model: sfm.sfm_model}
  align:
    type: align_axes
  register:
    type: register
    inputs: {photo_cloud: dense.photo_cloud, lidar: align.lidar, cameras: dense.cameras}
    coarse: {type: upright_fpfh}
  clip:
    type: clip
    inputs: {cloud: align.lidar, reference: register.registered, cameras: null,
             registration: null}
    method: {type: convex_hull}
  fuse:
    type: fuse
    inputs: {lidar: clip.clipped, photo: clip.reference_clipped, cameras: register.cameras,
             photos: scene.photos, registration: null}
    voxel_size_m: 0.01
    colour: {method: projection}
    photo_redundant_m: 0.03
  metrics:
    type: metrics              # the registration against the truth (the scan's kNN on a sample)
    max_points: 200000
    object_sizes: false
    inputs: {cloud: align.lidar, truth: scene.truth, registration: register.registration,
             alignment: align.yaw, cameras: dense.cameras}
  metrics_fused:
    type: metrics              # every object measured on the fused cloud
    max_points: 200000
    inputs: {cloud: fuse.fused, truth: scene.truth, registration: null, alignment: align.yaw}
