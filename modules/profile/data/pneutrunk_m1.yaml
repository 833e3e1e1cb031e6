# Identified by 'cascade identify' from data1.xlsx (sha256 b86d64d7088736d5...): static map RMS 1.098 deg on 2018 points (|alpha| <= 10 deg, P_agr 3.6-12 bar), 5th-order polynomial floor 0.757 deg
base: pneutrunk
name: pneutrunk_m1
bellows_angles_deg:
- 119.73778778142004
- 239.73778778142005
- 359.73778778142
bellows_order:
- 2
- 0
- 1
bending_stiffness_nm_per_rad: 19.999999989134654
bellows:
  free_length_coeffs_01mm:
  - 2.1318310346045752
  - -39.99999999999999
  - 304.21156748113225
  - 1200.0
  free_length_scale: 1.0
  effective_area_m2: 0.015885780789461623
sensor:
  bias_x_deg: -0.3646229773383115
  bias_y_deg: -1.6464307836997356
