# A 30 mm circle (radius 15 mm) at 10 mm/s, 3 mm below the home tip, about the chain's axis.
#   cascade run default --path examples/paths/circle_30mm.yaml --json
name: circle_30mm
limits: {speed_mm_s: 10, acceleration_mm_s2: 50, jerk_mm_s3: 500}
start: {position_mm: [15, 0, -3]}
path:
  - arc: {center_mm: [0, 0, -3], angle_deg: 360}
