# The demo: a synthetic scene with known truth, then every stage that exists so far.
# Run it with `bash scripts/demo.sh` (or `fusion run configs/demo.yaml --out runs/demo`).
name: demo
seed: 7
executor:
  type: local
  workers: 2
  max_in_flight: 4
stages:
  scene:
    type: synth
    scene:
      building:
        yaw_deg: 23.0          # the yaw align_axes must find (walls at 23°, 113°, ...)
      lidar:
        format: laz
        angular_resolution_deg: 0.25
        stations:              # the default three set-ups plus one close to the statue
          - {position: [-4.0, -2.4, 1.5]}
          - {position: [-0.5, 2.0, 1.7]}
          - {position: [4.0, -2.5, 1.4]}
          - {position: [3.2, 0.9, 1.6]}
      photos:
        count: 24
      photo_cloud:
        crop_radius: 1.5       # the photogrammetry covers the statue and the floor around it
  frames:
    type: frames               # the scene's handheld-style video: keep the sharp frames
    inputs: {video: scene.video}
    spacing_frames: 3          # the video holds each view for 3 frames (1 sharp, 2 blurred)
  sfm:
    type: sfm                  # pycolmap: cameras + a sparse coloured cloud (unscaled frame)
    inputs: {photos: frames.photos}
    max_num_features: 4096
    affine_shape: false
  dense:
    type: dense                # multi-view stereo on the CPU: the dense photo cloud (SfM frame)
    inputs: {sfm_model: sfm.sfm_model}
  align:
    type: align_axes
    inputs: {lidar: scene.lidar}
    min_confidence: 0.3
  register:
    type: register             # dense photo cloud (arbitrary scale, frame) onto the LiDAR
    # No region is picked: the cameras give gravity (photos are held upright), so the search
    # over the whole axis-aligned scan is over yaw, scale and position only.
    inputs: {photo_cloud: dense.photo_cloud, lidar: align.lidar, cameras: dense.cameras}
    coarse: {type: upright_fpfh}
  clip:
    type: clip                 # keep the LiDAR inside the registered photo cloud's convex hull
    inputs: {cloud: align.lidar, reference: register.registered, cameras: null, registration: null}
    method: {type: convex_hull}
  fuse:
    type: fuse                 # weighted voxel fusion; colour from the photos by projection
    inputs: {lidar: clip.clipped, photo: clip.reference_clipped, cameras: register.cameras,
             photos: frames.photos, registration: null}
    voxel_size_m: 0.01
    coarse_factor: 2
    photo_weight: 0.5
    colour: {method: projection}
    photo_redundant_m: 0.03    # where the LiDAR saw, keep its geometry; photo points fill gaps
  metrics:
    type: metrics              # the LiDAR: kNN, features, object sizes; the registration vs truth
    inputs: {cloud: align.lidar, truth: scene.truth, registration: register.registration,
             alignment: align.yaw, cameras: dense.cameras}
  metrics_fused:
    type: metrics              # the fused cloud: the statue's size measured on it
    inputs: {cloud: fuse.fused, truth: scene.truth, registration: null, alignment: align.yaw}
  report:
    type: report               # runs/demo/report/report.html: open it in a browser
    inputs: {cloud: fuse.fused, reference: clip.clipped}
