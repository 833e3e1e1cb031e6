# Identified by 'cascade identify --base pneutrunk_m2 --fit-points 150 --max-evaluations 25' (warm start from the previous fit, the area slope and tube volume added) from data2.xlsx (sha256 9c2eaeab729112d4...): static map RMS 1.181 deg on 1942 points (|alpha| <= 10 deg, P_agr 3.6-12 bar), 5th-order polynomial floor 0.858 deg
base: pneutrunk
name: pneutrunk_m2
bellows_angles_deg:
- 120.18540123583904
- 240.18540123583904
- 360.18540123583904
bellows_order:
- 2
- 0
- 1
bending_stiffness_nm_per_rad: 35.48516001151763
bellows:
  free_length_coeffs_01mm:
  - 1.1936045857163051
  - -34.238794205542824
  - 393.0139465790372
  - 1200.0
  free_length_scale: 1.0
  effective_area_m2: 0.004820847126560497
  area_slope_m2_per_m: -0.017223100371447995
  tube_volume_m3: 0.0001245463240244406
sensor:
  bias_x_deg: -0.30958667523391925
  bias_y_deg: -1.6409722674438927
