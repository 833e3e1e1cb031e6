# A single PneuTrunk module (a chain of length one), e.g. to drive the paper's test bench.
name: pneutrunk_1
module_count: 1
module_defaults:
  profile: pneutrunk
  feedforward: default      # the calibrated model shipped for the profile
  stiffness_bar: 9.0        # aggregate pressure P_agr = P1 + P2 + P3 [bar]
  adapter: sim
rates:
  task_rate_hz: 50
  control_rate_hz: 100
  physics_rate_hz: 1000
tool_offset_m: [0.0, 0.0, 0.0]
