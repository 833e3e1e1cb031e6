# Identified by 'cascade identify' from data2.xlsx (sha256 9c2eaeab729112d4...): static map RMS 1.199 deg on 1942 points (|alpha| <= 10 deg, P_agr 3.6-12 bar), 5th-order polynomial floor 0.858 deg
base: pneutrunk
name: pneutrunk_m2
bellows_angles_deg:
- 119.50903501008247
- 239.50903501008247
- 359.50903501008247
bellows_order:
- 2
- 0
- 1
bending_stiffness_nm_per_rad: 19.999992579035155
bellows:
  free_length_coeffs_01mm:
  - 1.9896860273672214
  - -39.99999999999999
  - 311.1519875687089
  - 1200.0
  free_length_scale: 1.0
  effective_area_m2: 0.008175896639750919
sensor:
  bias_x_deg: -0.36998781117867907
  bias_y_deg: -1.5981199042680585
