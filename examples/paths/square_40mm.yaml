# A 40 mm square at 20 mm/s in the plane 3 mm below the home tip, corners rounded (5 mm).
# Positions are relative to the tip at home (origin: start). The chain first moves point to
# point to `start` (home, all tilts zero, is singular along the chain's axis), then the path
# is timed from there:  cascade plan default --path examples/paths/square_40mm.yaml
name: square_40mm
limits: {speed_mm_s: 20, acceleration_mm_s2: 50, jerk_mm_s3: 500}
start: {position_mm: [20, 0, -3]}
path:
  - {position_mm: [20, 20, -3], blend_mm: 5}
  - {position_mm: [-20, 20, -3], blend_mm: 5}
  - {position_mm: [-20, -20, -3], blend_mm: 5}
  - {position_mm: [20, -20, -3], blend_mm: 5}
  - {position_mm: [20, 0, -3]}
