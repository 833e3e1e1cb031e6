# The PneuTrunk robot's size: seven default modules in series on the simulated twin. The base
# modules run stiffer than the configured 9 bar (raised at load to what carrying the chain
# above needs: 11.75 bar on module 1, inside the shipped model's 3.6-12.6 bar); eight such
# modules are refused at load.
name: pneutrunk_7
module_count: 7
module_defaults:
  profile: pneutrunk
  feedforward: default      # 'default', 'twin' (calibrate from the twin, cached) or a JSON file
  stiffness_bar: 9.0        # preferred P_agr per module [bar]
  adapter: {kind: sim}     # the twin; or {kind: opcua, ...} / {kind: udp, ...} (README: Driving a real PLC)
rates:
  task_rate_hz: 50          # resolver
  control_rate_hz: 100      # per-module FFvI
  physics_rate_hz: 1000     # twin integration (an integer multiple of the control rate)
resolver:
  weights:
    position_per_m: 1.0
    orientation_per_rad: 0.2
    damping: 0.001
    regularisation: 1.0e-7
    posture_per_rad: 1.0e-5
    stiffness_step: 1.0e-6
  limits:
    max_step_tilt_deg: 6.0
    max_step_stiffness_bar: 3.0
    pressure_min_bar: 0.0
    pressure_max_bar: 5.0
    max_gravity_sag_deg: 2.0
  position_tolerance_mm: 0.01
  orientation_tolerance_deg: 0.005
  max_iterations: 300
  restarts: 30             # restarts from other starts when stalled short of the goal
  restart_below_mm: 5.0    # ... but only if the residual is below this
  restart_below_deg: 2.0
tool_offset_m: [0.0, 0.0, 0.0]
payload:
  mass_kg: 0.0
  offset_m: [0.0, 0.0, 0.0]
fault_policy: hold_all      # on any module's fault: hold_all, vent_all or vent_faulted
overrun_fault_cycles: 10    # consecutive control-period overruns that are a fault (hardware adapters)
viewer:
  enabled: false
  trail: true
