# Identified by 'cascade identify data3.xlsx --columns p1_bar,p2_bar,p3_bar,alpha_x_deg,alpha_y_deg,skip --base pneutrunk_m3 --name pneutrunk_m3 --fit-points 150 --max-evaluations 40' (warm start from the session-4 pneutrunk_m3; the bellows angles and the y sensor's scale added) from data3.xlsx (sha256 01928c56b358a7e8..., all rows): static map RMS 0.459 deg on 1792 points (|alpha| <= 10 deg, P_agr 3.6-12 bar), 5th-order polynomial floor 0.318 deg
base: pneutrunk
name: pneutrunk_m3
bellows_angles_deg:
- 116.35422513792054
- 239.26291612709326
- 362.9602186787838
bellows_order:
- 2
- 0
- 1
bending_stiffness_nm_per_rad: 1.1005713570606201
bellows:
  free_length_coeffs_01mm:
  - 3.470800270485736
  - -53.17863547494145
  - 352.73375610849615
  - 1200.0
  free_length_scale: 1.0
  effective_area_m2: 0.0008324843255935611
  area_slope_m2_per_m: -0.0002930182405424859
  tube_volume_m3: 0.0009936942606455202
sensor:
  bias_x_deg: -1.1963371464386066
  bias_y_deg: -1.3003653360649834
  scale_y: 0.8528618621900904
