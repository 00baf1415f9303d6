# Three pads 120 degrees apart on a 5 cm cylinder: the precision grasp of the paper (Fig. 7 left).
name: tripod-120
object: {shape: cylinder, radius_m: 0.025}
friction_coefficient: 0.9
dims: 3
pads:
  - {id: 1, angle_deg: 90, height_m: 0.0}
  - {id: 2, angle_deg: 210, height_m: 0.0}
  - {id: 3, angle_deg: 330, height_m: 0.0}
