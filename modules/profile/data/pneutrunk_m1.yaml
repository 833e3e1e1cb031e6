# Identified by 'cascade identify --base pneutrunk_m1 --fit-points 150 --max-evaluations 25' (warm start from the previous fit, the area slope and tube volume added) from data1.xlsx (sha256 b86d64d7088736d5...): static map RMS 1.085 deg on 2018 points (|alpha| <= 10 deg, P_agr 3.6-12 bar), 5th-order polynomial floor 0.757 deg
base: pneutrunk
name: pneutrunk_m1
bellows_angles_deg:
- 119.7907497477542
- 239.7907497477542
- 359.7907497477542
bellows_order:
- 2
- 0
- 1
bending_stiffness_nm_per_rad: 63.51933337755564
bellows:
  free_length_coeffs_01mm:
  - 0.8855530104092016
  - -33.915365771923035
  - 406.981154480933
  - 1200.0
  free_length_scale: 1.0
  effective_area_m2: 0.007276945514863134
  area_slope_m2_per_m: -0.02830033073422912
  tube_volume_m3: 7.072256181144947e-05
sensor:
  bias_x_deg: -0.2833227899535679
  bias_y_deg: -1.5632585278931195
