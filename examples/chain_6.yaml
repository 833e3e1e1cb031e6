# Six modules listed one by one: the base modules carry the rest of the chain, so they run
# stiffer (inside the shipped model's 6-10.8 bar); the tip carries a 0.3 kg gripper 40 mm
# beyond the last plate.
name: pneutrunk_6
module_defaults:
  profile: pneutrunk
  feedforward: default
  adapter: sim
modules:
  - stiffness_bar: 10.5
  - stiffness_bar: 10.0
  - stiffness_bar: 9.5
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
  mass_kg: 0.3
  offset_m: [0.0, 0.0, 0.02]
