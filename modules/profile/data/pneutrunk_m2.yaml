# Identified by 'cascade identify data2.xlsx --columns p1_bar,p2_bar,p3_bar,alpha_x_deg,alpha_y_deg,skip --base pneutrunk_m3 --name pneutrunk_m2 --fit-points 150 --max-evaluations 40' (warm start from the session-4 pneutrunk_m3; the bellows angles and the y sensor's scale added) from data2.xlsx (sha256 9c2eaeab729112d4..., rows 1332-4913, 4914-4914): static map RMS 0.468 deg on 1692 points (|alpha| <= 10 deg, P_agr 3.6-12 bar), 5th-order polynomial floor 0.318 deg
# The run selection keeps rows 1332-4914 of data2.xlsx, which are byte-identical to data3.xlsx's rows 1332-4914 (rows 1-1331, this file's own 0-3 bar sweep, contradict them by 3.5-6.2 deg RMS and are dropped), so pneutrunk_m1 and pneutrunk_m2 are the same fit, of data3's module.
base: pneutrunk
name: pneutrunk_m2
bellows_angles_deg:
- 115.32427408968626
- 238.79322147919876
- 363.55263309182465
bellows_order:
- 2
- 0
- 1
bending_stiffness_nm_per_rad: 1.9088755288591805
bellows:
  free_length_coeffs_01mm:
  - 4.224010519248991
  - -60.510519439026226
  - 374.417918957926
  - 1200.0
  free_length_scale: 1.0
  effective_area_m2: 0.002060301458827941
  area_slope_m2_per_m: -0.001226465664555696
  tube_volume_m3: 0.0009888035385793405
sensor:
  bias_x_deg: -1.3259640638703893
  bias_y_deg: -1.2329934731526844
  scale_y: 0.85723112756467
