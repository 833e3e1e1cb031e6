# Dynamics fitted by 'cascade twin fit-dynamics -o pneutrunk_table5.yaml --max-evaluations 50' (issue 12) to the paper's Table 5 PID column (Table 4 gains): cost 8.846 (start 16.446) after 49 closed-loop simulations. The statics are the default module's (its feed-forward model applies).
base: pneutrunk
name: pneutrunk_table5
regulator:
  fill_time_constant_s: 0.02
  exhaust_time_constant_s: 0.9743977851435613
  dead_time_s: 0.03651493039174204
bending_creep_stiffness_nm_per_rad: 589.9347435829637
bending_creep_time_s: 0.9771482305845591
joint_friction_nm: 0.2956266576529632
