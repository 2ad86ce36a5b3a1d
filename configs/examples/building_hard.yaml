# The hard scene of issue 19: a whole multi-room building scanned from most of its rooms, and
# photos of one statue in one room. With seed 19 the scan has 5 240 907 points, of which the
# statue's are 4 956 (0.095 %); generating it took 193 s on 2 shared cores. A registration that
# finds the statue with no hint searches the whole building: the stages after `scene` are the
# demo's chain (photos → sfm → dense → register onto the axis-aligned scan with no hint →
# metrics against the truth), and registration.json's `coarse:upright_fpfh` step and its
# `attempt.time_s_all` are the time spent finding the statue. The statue stands off its room's
# centre: at the centre of the rectangular room (-3.5, 4.75) its half-turned twin fitted the
# statue and the room at 99.4 % of the right alignment, a true ambiguity, and was refused.
#
# Plan (building frame: origin at the floor's centre, x along the 30 m length, y along the
# 16 m width; the LiDAR file has the building turned by yaw_deg):
#
#   y =  8 +--------+-------------+-----------+--------+
#          |   D    |      E      |     F     |   G    |   north rooms (E: the statue)
#   y =1.5 +--------+-------------+-----------+--------+   partition 1
#   entry  |                 corridor                  |
#   y = -1 +--------+-------------+------------+-------+   partition 0
#          |   A    |      B      |        C           |   south rooms
#   y = -8 +--------+-------------+--------------------+
#        x=-15    x=-6          x=4                  x=15   (north side: x = -9, 2, 9)
#
# Doors: from the corridor into every room (partition 0 at x = -8, -1.5, 6; partition 1 at
# x = -12.5, -4.5, 0.5, 5, 11), between A and B, D and E, F and G, and the entrance in the west
# wall; windows in the outer walls of every room and at the corridor's east end. Eight rooms
# (seven and the corridor), sixteen objects of the three types in different sizes and headings
# (a smaller, squatter statue, `bust`, stands in room C), nine LiDAR stations (one per room, two
# in the corridor) and 24 photos of the statue as in the demo.
# Run: fusion run configs/examples/building_hard.yaml --out runs/building_hard
name: building_hard
seed: 19
executor: {type: local, workers: 2, max_in_flight: 4}
stages:
  scene:
    type: synth
    scene:
      building:
        length: 30.0
        width: 16.0
        height: 3.0
        wall_thickness: 0.3
        yaw_deg: 17.0           # the yaw align_axes must find
        openings:
          - {wall: west, centre: 0.25, width: 1.2, sill: 0.0, height: 2.1}    # entrance
          - {wall: west, centre: -4.5, width: 1.4, sill: 0.9, height: 1.3}    # A
          - {wall: west, centre: 5.0, width: 1.2, sill: 0.9, height: 1.3}     # D
          - {wall: south, centre: -10.5, width: 1.6, sill: 0.9, height: 1.3}  # A
          - {wall: south, centre: -1.0, width: 2.2, sill: 0.9, height: 1.3}   # B
          - {wall: south, centre: 9.5, width: 1.6, sill: 0.9, height: 1.3}    # C
          - {wall: east, centre: -4.5, width: 1.6, sill: 1.0, height: 1.2}    # C
          - {wall: east, centre: 0.25, width: 1.0, sill: 1.0, height: 1.2}    # corridor
          - {wall: east, centre: 4.5, width: 1.6, sill: 1.0, height: 1.2}     # G
          - {wall: north, centre: -12.0, width: 1.4, sill: 0.9, height: 1.3}  # D
          - {wall: north, centre: -3.5, width: 1.8, sill: 0.9, height: 1.3}   # E
          - {wall: north, centre: 5.5, width: 1.6, sill: 0.9, height: 1.3}    # F
          - {wall: north, centre: 12.0, width: 1.4, sill: 0.9, height: 1.3}   # G
        partitions:
          - axis: x                # 0: corridor / south rooms; doors into A, B, C
            offset: -1.0
            openings: [{centre: -8.0, width: 1.0}, {centre: -1.5, width: 1.0},
                       {centre: 6.0, width: 1.0}]
          - axis: x                # 1: corridor / north rooms; doors into D, E (two), F, G
            offset: 1.5
            openings: [{centre: -12.5, width: 0.9}, {centre: -4.5, width: 1.0},
                       {centre: 0.5, width: 0.9}, {centre: 5.0, width: 1.0},
                       {centre: 11.0, width: 0.9}]
          - {axis: y, offset: -6.0, end: -1.0, openings: [{centre: -5.5, width: 0.9}]}  # A | B
          - {axis: y, offset: 4.0, end: -1.0}                                          # B | C
          - {axis: y, offset: -9.0, start: 1.5, openings: [{centre: 5.0, width: 0.9}]}  # D | E
          - {axis: y, offset: 2.0, start: 1.5, thickness: 0.2}                          # E | F
          - {axis: y, offset: 9.0, start: 1.5, openings: [{centre: 6.5, width: 0.9}]}   # F | G
      objects:
        # A: two crates and a bench
        - {name: crate_a1, type: box, size: [1.2, 0.8, 0.9], position: [-13.0, -6.5], yaw_deg: 5.0}
        - {name: crate_a2, type: box, size: [0.6, 0.6, 0.6], position: [-11.6, -7.0], yaw_deg: 30.0}
        - {name: bench_a, type: bench, size: [1.8, 0.45, 0.45], position: [-9.0, -2.2]}
        # B: a table-sized box and a long bench
        - {name: table_b, type: box, size: [1.6, 0.8, 0.75], position: [0.5, -5.5], yaw_deg: 12.0}
        - {name: bench_b, type: bench, size: [2.4, 0.5, 0.45], position: [-3.5, -7.2], yaw_deg: -4.0}
        # C: a smaller, squatter statue and a tall shelf against the south wall
        - {name: bust, type: statue, size: [0.5, 0.45, 1.0], position: [12.5, -3.0], yaw_deg: 60.0}
        - {name: shelf_c, type: box, size: [2.0, 0.6, 2.0], position: [7.0, -7.4]}
        # corridor: a bench against the north side
        - {name: bench_corridor, type: bench, size: [1.6, 0.4, 0.45], position: [3.0, 1.1]}
        # D: a cabinet
        - {name: cabinet_d, type: box, size: [1.0, 0.5, 1.9], position: [-14.2, 6.5], yaw_deg: 90.0}
        # E: the target statue, a bench and a crate
        - {name: statue, type: statue, size: [0.8, 0.6, 1.8], position: [-4.6, 5.4], yaw_deg: -25.0}
        - {name: bench_e, type: bench, size: [2.0, 0.45, 0.45], position: [-7.0, 7.3], yaw_deg: 3.0}
        - {name: crate_e, type: box, size: [0.5, 0.5, 0.5], position: [0.8, 6.8], yaw_deg: 20.0}
        # F: two crates of different shapes
        - {name: crate_f1, type: box, size: [0.8, 0.8, 0.8], position: [7.5, 6.8], yaw_deg: 15.0}
        - {name: crate_f2, type: box, size: [0.7, 0.5, 1.1], position: [3.5, 3.0], yaw_deg: -10.0}
        # G: a bench across the room and a low crate
        - {name: bench_g, type: bench, size: [1.5, 0.4, 0.45], position: [12.5, 3.0], yaw_deg: 90.0}
        - {name: crate_g, type: box, size: [1.0, 1.0, 0.5], position: [13.5, 6.8], yaw_deg: 45.0}
      target_object: statue
      lidar:
        format: laz
        angular_resolution_deg: 0.3
        stations:
          - {position: [-10.5, -4.5, 1.5]}   # A
          - {position: [-1.0, -4.0, 1.6]}    # B
          - {position: [9.5, -4.0, 1.45]}    # C
          - {position: [-8.0, 0.25, 1.6]}    # corridor, west
          - {position: [7.0, 0.25, 1.6]}     # corridor, east
          - {position: [-12.0, 4.5, 1.5]}    # D
          - {position: [-6.0, 3.0, 1.65]}    # E, about 3 m from the statue
          - {position: [5.5, 5.0, 1.5]}      # F
          - {position: [12.0, 5.5, 1.55]}    # G
      photos:
        count: 24
      photo_cloud:
        crop_radius: 1.5         # the photogrammetry covers the statue and the floor around it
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
    inputs: {lidar: scene.lidar}
  register:
    type: register             # no hint: gravity from the cameras, the whole scan searched
    inputs: {photo_cloud: dense.photo_cloud, lidar: align.lidar, cameras: dense.cameras}
    coarse: {type: upright_fpfh}
  metrics:
    type: metrics              # the registration against the truth
    max_points: 200000
    object_sizes: false
    inputs: {cloud: align.lidar, truth: scene.truth, registration: register.registration,
             alignment: align.yaw, cameras: dense.cameras}
