# Pick and place: over the pick point, down, stiffen to hold the part (P_agr 9 -> 10.5 bar on
# every module while the tip stays put), lift, carry across with a rounded corner, set down,
# soften again. The stiffness changes are planned alongside the motion under the regulators'
# P_agr rates; the dwell waypoints give the ramps their time.
#   cascade plan default --path examples/paths/pick_and_place.yaml
name: pick_and_place
limits: {speed_mm_s: 15, acceleration_mm_s2: 40, jerk_mm_s3: 400}
start: {position_mm: [15, -15, -3]}
path:
  - {position_mm: [15, -15, -5]}                                       # down to the part
  - {position_mm: [15, -15, -5], stiffness_bar: 10.5, duration_s: 1.0}  # grip: stiffen
  - {position_mm: [15, -15, -3]}                                       # lift
  - {position_mm: [-15, -15, -3], blend_mm: 6}                         # carry ...
  - {position_mm: [-15, 15, -3]}                                       # ... round the corner
  - {position_mm: [-15, 15, -5]}                                       # set down
  - {position_mm: [-15, 15, -5], stiffness_bar: 9.0, duration_s: 1.0}   # release: soften
  - {position_mm: [-15, 15, -3]}                                       # back up
