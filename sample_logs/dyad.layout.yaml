# Four pads at 120-60-120-60 degrees on a 5 cm cylinder: the human-human experiment of the paper
# (Fig. 7 right). Partner one holds the adjacent pads 1-2, partner two the adjacent pads 3-4.
name: dyad-120-60-120-60
object: {shape: cylinder, radius_m: 0.025}
friction_coefficient: 0.9
dims: 3
pads:
  - {id: 1, angle_deg: 0, height_m: 0.0}
  - {id: 2, angle_deg: 60, height_m: 0.0}
  - {id: 3, angle_deg: 180, height_m: 0.0}
  - {id: 4, angle_deg: 240, height_m: 0.0}
partners:
  partner1: [1, 2]
  partner2: [3, 4]
