# Identified by 'cascade identify data3.xlsx --columns p1_bar,p2_bar,p3_bar,alpha_x_deg,alpha_y_deg,skip --base pneutrunk_m3 --name pneutrunk_m3 --fit-points 150 --max-evaluations 40 --hold effective_area_m2,tube_volume_m3,area_slope_m2_per_m' (warm start from the session-4 pneutrunk_m3; the bellows angles and the y sensor's scale added; the stiffness scale held at that fit's) from data3.xlsx (sha256 01928c56b358a7e8..., all rows): static map RMS 0.492 deg on 1792 points (|alpha| <= 10 deg, P_agr 3.6-12 bar), 5th-order polynomial floor 0.318 deg
base: pneutrunk
name: pneutrunk_m3
bellows_angles_deg:
- 114.59904880737777
- 238.87473277877604
- 364.72985656053027
bellows_order:
- 2
- 0
- 1
bending_stiffness_nm_per_rad: 71.09901046618941
bellows:
  free_length_coeffs_01mm:
  - 4.207334598867559
  - -66.54878771229055
  - 507.73267049752974
  - 1200.0
  free_length_scale: 1.0
  effective_area_m2: 0.008761638122894716
  area_slope_m2_per_m: -0.02566490064576957
  tube_volume_m3: 0.000326006018752639
sensor:
  bias_x_deg: -1.727276557913137
  bias_y_deg: -1.0830839041784757
  scale_y: 0.8722133231191636
