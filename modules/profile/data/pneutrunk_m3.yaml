# Identified by 'cascade identify --base pneutrunk_m3 --fit-points 150 --max-evaluations 25' (warm start from the previous fit, the area slope and tube volume added) from data3.xlsx (sha256 01928c56b358a7e8...): static map RMS 0.649 deg on 1792 points (|alpha| <= 10 deg, P_agr 3.6-12 bar), 5th-order polynomial floor 0.318 deg
base: pneutrunk
name: pneutrunk_m3
bellows_angles_deg:
- 119.6776066396565
- 239.67760663965652
- 359.6776066396565
bellows_order:
- 2
- 0
- 1
bending_stiffness_nm_per_rad: 27.75494105709067
bellows:
  free_length_coeffs_01mm:
  - 2.5617408442633547
  - -41.2407383159894
  - 335.9360906123703
  - 1200.0
  free_length_scale: 1.0
  effective_area_m2: 0.008761638122894716
  area_slope_m2_per_m: -0.02566490064576957
  tube_volume_m3: 0.000326006018752639
sensor:
  bias_x_deg: -0.5438541133574295
  bias_y_deg: -1.5398231525733321
