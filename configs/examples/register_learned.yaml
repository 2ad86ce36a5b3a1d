# A learned registration: a small synthetic scene (one statue in a room), then the register
# stage with the committed learned models (fusion/registration/learned/weights/, see its
# README.md):
#   coarse: deepgmr (any rotation; DeepGMR-style learned Gaussian mixtures, then the pose
#           that makes the photo cloud most likely under the LiDAR's mixture),
#   fine:   rpmnet (RPM-Net-style soft matching), then point-to-point and point-to-plane ICP.
# Run: fusion run configs/examples/register_learned.yaml --out /tmp/learned
# The networks normalise each cloud to unit radius, so both clouds must cover about the same
# region: the LiDAR is cropped to a sphere about the statue (hints.roi) of the photo cloud's
# crop radius.
name: register_learned
seed: 3
stages:
  scene:
    type: synth
    scene:
      building: {yaw_deg: 0.0}
      objects:
        - {name: statue, type: statue, size: [0.8, 0.6, 1.8], position: [0.0, 0.0], yaw_deg: -40.0}
      target_object: statue
      lidar: {format: las, angular_resolution_deg: 0.4}
      photos: {count: 12, width: 400, height: 300}
      photo_cloud: {points: 60000, crop_radius: 1.5}   # 1.5 × the statue's half diagonal
  register:
    type: register
    inputs: {photo_cloud: scene.photo_cloud, lidar: scene.lidar}
    hints:
      roi:   # the statue's box centre (lidar_local (0, 0, 0.9) + georef offset), 1.5 half diagonals
        centre: [500000.0, 5400000.0, 100.9]
        radius: 1.55
    coarse: {type: deepgmr}
    fine:
      - {type: rpmnet}
      - {type: icp_point_to_point, with_scale: true, max_iterations: 30}
      - {type: icp_point_to_plane, with_scale: true}
