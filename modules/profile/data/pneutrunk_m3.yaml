# Identified by 'cascade identify' from data3.xlsx (sha256 01928c56b358a7e8...): static map RMS 0.665 deg on 1792 points (|alpha| <= 10 deg, P_agr 3.6-12 bar), 5th-order polynomial floor 0.318 deg
base: pneutrunk
name: pneutrunk_m3
bellows_angles_deg:
- 119.25024854499263
- 239.25024854499264
- 359.25024854499264
bellows_order:
- 2
- 0
- 1
bending_stiffness_nm_per_rad: 19.99999999999932
bellows:
  free_length_coeffs_01mm:
  - 2.3117217751526007
  - -39.999999999979444
  - 297.7677603729839
  - 1200.0
  free_length_scale: 1.0
  effective_area_m2: 0.026018458597521686
sensor:
  bias_x_deg: -0.5076812345738797
  bias_y_deg: -1.5191323138837438
