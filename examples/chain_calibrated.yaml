# Three real PneuTrunk modules, each with its own calibrated feed-forward model.
#
# The models are not in the repository: they are calibrated from the lab's measured clouds
# (../shared/data/pneutrunk/, not copied here). Write them next to this file with
#
#   for k in 1 2 3; do
#     cascade calibrate ../shared/data/pneutrunk/data$k.xlsx \
#       --columns p1_bar,p2_bar,p3_bar,alpha_x_deg,alpha_y_deg,skip --runs all \
#       -o examples/calibrated/module_$k.json
#   done
#
# (run from the repository root; about 30 s each). --runs all keeps every row: the three files
# share rows 1332-4914 (identical), and data1 and data2 differ from data3 only in their first
# 1331 rows, a 0-3 bar sweep that the shared rows contradict by 3.5-6 deg RMS. Without it the
# calibrator drops those rows (the accurate choice, see the README), and modules 1 and 2 get
# the same model. Each model's validity is the measured tilt
# region of each P_agr level; the resolver keeps every module's targets inside its own region.
# Then e.g.:  cascade resolve examples/chain_calibrated.yaml --pose 0.01 0.02 0.5
name: pneutrunk_calibrated_3
modules:
  - {feedforward: calibrated/module_1.json, stiffness_bar: 9.0}
  - {feedforward: calibrated/module_2.json, stiffness_bar: 9.0}
  - {feedforward: calibrated/module_3.json, stiffness_bar: 9.0}
module_defaults:
  profile: pneutrunk
  adapter: sim
rates:
  task_rate_hz: 50
  control_rate_hz: 100
  physics_rate_hz: 1000
tool_offset_m: [0.0, 0.0, 0.05]
