# Six modules listed one by one: the base modules carry the rest of the chain, so they run
# stiffer; the tool frame sits 40 mm beyond the last plate. No payload: on the twin the base
# modules of a six-module chain need more aggregate pressure to carry one than the shipped
# feed-forward model covers (8.4-12 bar); calibrate a wider model first (cascade calibrate).
name: pneutrunk_6
module_defaults:
  profile: pneutrunk
  feedforward: default
  adapter: sim
modules:
  - stiffness_bar: 12.0
  - stiffness_bar: 11.0
  - stiffness_bar: 10.0
  - stiffness_bar: 9.0
  - stiffness_bar: 9.0
  - stiffness_bar: 9.0
    tilt_limits_x_deg: [-8.0, 8.0]
    tilt_limits_y_deg: [-8.0, 8.0]
rates:
  task_rate_hz: 25
  control_rate_hz: 100
  physics_rate_hz: 1000
tool_offset_m: [0.0, 0.0, 0.04]
payload:
  mass_kg: 0.0
  offset_m: [0.0, 0.0, 0.0]
