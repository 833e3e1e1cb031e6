# The path the reference lead is identified on (examples/paths/track.py): a triangle at
# 15 mm/s with rounded corners. It is not one of the evaluated paths (the square, the circle).
name: training_triangle
limits: {speed_mm_s: 15, acceleration_mm_s2: 50, jerk_mm_s3: 500}
start: {position_mm: [-10, -10, -3]}
path:
  - {position_mm: [25, -10, -3], blend_mm: 4}
  - {position_mm: [25, 15, -3], blend_mm: 4}
  - {position_mm: [-10, -10, -3]}
