# KUKA LBR iiwa 14 (pybullet_data's model.urdf, no tool). Body spheres hand-placed from the URDF's
# kinematic skeleton and inertial origins at the zero configuration (the arm stands straight up):
# 22 spheres of 5-10 cm, centres in each link's own frame. Load with torchsgfp.robots.load_robot.
type: urdf
urdf: kuka_iiwa/model.urdf
base_xyz: [0, 0, 0]
base_rpy: [0, 0, 0]
workspace_dim: 3
surface_points: 6
# Link pairs never checked for self-collision besides adjacent ones: overlapping at the home
# configuration (all zeros) or never overlapping in 20000 random configurations
# (torchsgfp.robots.self_collision.default_ignore, seed 0). Recompute after editing the spheres.
self_collision_ignore:
  - [lbr_iiwa_link_0, lbr_iiwa_link_2]
  - [lbr_iiwa_link_0, lbr_iiwa_link_3]
  - [lbr_iiwa_link_0, lbr_iiwa_link_4]
  - [lbr_iiwa_link_1, lbr_iiwa_link_3]
  - [lbr_iiwa_link_1, lbr_iiwa_link_4]
  - [lbr_iiwa_link_1, lbr_iiwa_link_5]
  - [lbr_iiwa_link_1, lbr_iiwa_link_6]
  - [lbr_iiwa_link_1, lbr_iiwa_link_7]
  - [lbr_iiwa_link_2, lbr_iiwa_link_4]
  - [lbr_iiwa_link_2, lbr_iiwa_link_5]
  - [lbr_iiwa_link_2, lbr_iiwa_link_6]
  - [lbr_iiwa_link_2, lbr_iiwa_link_7]
  - [lbr_iiwa_link_3, lbr_iiwa_link_5]
  - [lbr_iiwa_link_3, lbr_iiwa_link_6]
  - [lbr_iiwa_link_3, lbr_iiwa_link_7]
  - [lbr_iiwa_link_4, lbr_iiwa_link_6]
  - [lbr_iiwa_link_4, lbr_iiwa_link_7]
spheres:
  # lbr_iiwa_link_0 (the fixed base: its spheres stay above the mounting plane z = 0, by 1 cm)
  - {link: lbr_iiwa_link_0, centre: [0, 0, 0.11], radius: 0.1}
  - {link: lbr_iiwa_link_0, centre: [-0.1, 0, 0.09], radius: 0.08}
  - {link: lbr_iiwa_link_0, centre: [0, 0, 0.15], radius: 0.09}
  # lbr_iiwa_link_1
  - {link: lbr_iiwa_link_1, centre: [0, 0, 0.0425], radius: 0.09}
  - {link: lbr_iiwa_link_1, centre: [0, -0.03, 0.1125], radius: 0.09}
  - {link: lbr_iiwa_link_1, centre: [0, 0, 0.1825], radius: 0.08}
  # lbr_iiwa_link_2
  - {link: lbr_iiwa_link_2, centre: [0, 0.03, 0.03], radius: 0.08}
  - {link: lbr_iiwa_link_2, centre: [0, 0.09, 0.04], radius: 0.08}
  - {link: lbr_iiwa_link_2, centre: [0, 0.15, 0], radius: 0.08}
  # lbr_iiwa_link_3
  - {link: lbr_iiwa_link_3, centre: [0, 0, 0.0155], radius: 0.08}
  - {link: lbr_iiwa_link_3, centre: [0, 0.03, 0.0855], radius: 0.075}
  - {link: lbr_iiwa_link_3, centre: [0, 0.03, 0.1455], radius: 0.075}
  - {link: lbr_iiwa_link_3, centre: [0, 0, 0.1955], radius: 0.075}
  # lbr_iiwa_link_4
  - {link: lbr_iiwa_link_4, centre: [0, 0.04, 0.03], radius: 0.075}
  - {link: lbr_iiwa_link_4, centre: [0, 0.1, 0.03], radius: 0.075}
  - {link: lbr_iiwa_link_4, centre: [0, 0.16, 0], radius: 0.07}
  # lbr_iiwa_link_5
  - {link: lbr_iiwa_link_5, centre: [0, 0.02, 0.0355], radius: 0.07}
  - {link: lbr_iiwa_link_5, centre: [0, 0.02, 0.0955], radius: 0.07}
  - {link: lbr_iiwa_link_5, centre: [0, 0, 0.1555], radius: 0.065}
  # lbr_iiwa_link_6
  - {link: lbr_iiwa_link_6, centre: [0, 0, 0], radius: 0.075}
  - {link: lbr_iiwa_link_6, centre: [0, 0.05, 0], radius: 0.06}
  # lbr_iiwa_link_7
  - {link: lbr_iiwa_link_7, centre: [0, 0, 0.019], radius: 0.05}
