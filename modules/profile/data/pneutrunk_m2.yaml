# Identified by 'cascade identify data2.xlsx --columns p1_bar,p2_bar,p3_bar,alpha_x_deg,alpha_y_deg,skip --base pneutrunk_m1 --name pneutrunk_m2 --fit-points 150 --max-evaluations 40 --hold effective_area_m2,tube_volume_m3,area_slope_m2_per_m' (warm start from pneutrunk_m1, the same rows; the bellows angles and the y sensor's scale added; the stiffness scale held at that fit's) from data2.xlsx (sha256 9c2eaeab729112d4..., rows 1332-4913, 4914-4914): static map RMS 0.492 deg on 1692 points (|alpha| <= 10 deg, P_agr 3.6-12 bar), 5th-order polynomial floor 0.318 deg
# The run selection keeps rows 1332-4914 of data2.xlsx, which are byte-identical to data3.xlsx's rows 1332-4914 (rows 1-1331, this file's own 0-3 bar sweep, contradict them by 3.5-6.2 deg RMS and are dropped), so pneutrunk_m1 and pneutrunk_m2 are the same fit, of data3's module.
base: pneutrunk
name: pneutrunk_m2
bellows_angles_deg:
- 113.66554917906275
- 239.1150495367014
- 364.8845518005138
bellows_order:
- 2
- 0
- 1
bending_stiffness_nm_per_rad: 72.57343794382021
bellows:
  free_length_coeffs_01mm:
  - 3.897595813821926
  - -64.57968133893209
  - 508.44265800248803
  - 1200.0
  free_length_scale: 1.0
  effective_area_m2: 0.008761638122894716
  area_slope_m2_per_m: -0.02566490064576957
  tube_volume_m3: 0.000326006018752639
sensor:
  bias_x_deg: -1.7430797828430094
  bias_y_deg: -0.8917413933450196
  scale_y: 0.8704994919526925
