# Franka Emika Panda with its gripper, fingers held fully open (0.04 m each: the widest hand).
# Body spheres hand-placed from the URDF's kinematic skeleton and inertial origins at the zero
# configuration (the URDF ships without meshes): 45 spheres, 6-8 cm on the arm, covering each link
# with some margin; centres are in each link's own frame. Load with torchsgfp.robots.load_robot.
type: urdf
urdf: franka_panda/panda.urdf
fixed_joints: {panda_finger_joint1: 0.04}   # panda_finger_joint2 mimics it
base_xyz: [0, 0, 0]       # the base link in the map frame, metres
base_rpy: [0, 0, 0]
workspace_dim: 3
surface_points: 6         # samples per sphere surface besides its centre: 0, 6, 14 or 26
# Link pairs never checked for self-collision besides adjacent ones: overlapping at the home
# configuration (all zeros) or never overlapping in 20000 random configurations
# (torchsgfp.robots.self_collision.default_ignore, seed 0). Recompute after editing the spheres.
self_collision_ignore:
  - [panda_hand, panda_link3]
  - [panda_hand, panda_link4]
  - [panda_hand, panda_link5]
  - [panda_leftfinger, panda_link3]
  - [panda_link0, panda_link2]
  - [panda_link0, panda_link3]
  - [panda_link1, panda_link3]
  - [panda_link1, panda_link4]
  - [panda_link2, panda_link4]
  - [panda_link3, panda_link5]
  - [panda_link3, panda_link6]
  - [panda_link3, panda_link7]
  - [panda_link3, panda_rightfinger]
  - [panda_link4, panda_link6]
  - [panda_link4, panda_link7]
  - [panda_link5, panda_link7]
  - [panda_link5, panda_rightfinger]
  - [panda_link6, panda_rightfinger]
spheres:
  # panda_link0 (the fixed base: its spheres stay above the mounting plane z = 0, by 1 cm, so
  # that a map whose data ends at the floor contains every body point)
  - {link: panda_link0, centre: [0, 0, 0.09], radius: 0.08}
  - {link: panda_link0, centre: [-0.08, 0, 0.08], radius: 0.07}
  - {link: panda_link0, centre: [0.06, 0, 0.07], radius: 0.06}
  - {link: panda_link0, centre: [0, 0, 0.15], radius: 0.07}
  - {link: panda_link0, centre: [-0.06, 0, 0.15], radius: 0.06}
  # panda_link1
  - {link: panda_link1, centre: [0, 0, -0.153], radius: 0.07}
  - {link: panda_link1, centre: [0, 0, -0.093], radius: 0.07}
  - {link: panda_link1, centre: [0, -0.03, -0.043], radius: 0.07}
  - {link: panda_link1, centre: [0, -0.05, 0], radius: 0.06}
  # panda_link2
  - {link: panda_link2, centre: [0, 0, 0.05], radius: 0.065}
  - {link: panda_link2, centre: [0, 0, 0], radius: 0.07}
  - {link: panda_link2, centre: [0, -0.057, 0], radius: 0.065}
  - {link: panda_link2, centre: [0, -0.107, 0.02], radius: 0.065}
  - {link: panda_link2, centre: [0, -0.157, 0], radius: 0.065}
  # panda_link3
  - {link: panda_link3, centre: [0, 0, -0.109], radius: 0.065}
  - {link: panda_link3, centre: [0, 0, -0.059], radius: 0.065}
  - {link: panda_link3, centre: [0.04, 0.02, -0.019], radius: 0.065}
  - {link: panda_link3, centre: [0.0825, 0.04, 0], radius: 0.06}
  # panda_link4
  - {link: panda_link4, centre: [0, 0, 0.03], radius: 0.065}
  - {link: panda_link4, centre: [-0.0225, 0.041, 0.02], radius: 0.065}
  - {link: panda_link4, centre: [-0.0525, 0.081, 0], radius: 0.06}
  - {link: panda_link4, centre: [-0.0825, 0.111, 0], radius: 0.06}
  # panda_link5
  - {link: panda_link5, centre: [0, 0.02, -0.233], radius: 0.06}
  - {link: panda_link5, centre: [0, 0.04, -0.173], radius: 0.06}
  - {link: panda_link5, centre: [0, 0.05, -0.113], radius: 0.055}
  - {link: panda_link5, centre: [0, 0.03, -0.063], radius: 0.055}
  - {link: panda_link5, centre: [0, 0, -0.033], radius: 0.06}
  # panda_link6
  - {link: panda_link6, centre: [0, 0.017, 0], radius: 0.06}
  - {link: panda_link6, centre: [0, 0, 0.05], radius: 0.05}
  - {link: panda_link6, centre: [0.04, 0.017, 0], radius: 0.06}
  - {link: panda_link6, centre: [0.088, 0.027, 0], radius: 0.055}
  # panda_link7
  - {link: panda_link7, centre: [0, 0, 0.033], radius: 0.05}
  - {link: panda_link7, centre: [0, 0, 0.068], radius: 0.05}
  - {link: panda_link7, centre: [0, 0, 0.098], radius: 0.05}
  # panda_hand (placed in its own frame)
  - {link: panda_hand, centre: [0, -0.08, 0.035], radius: 0.04}
  - {link: panda_hand, centre: [0, -0.04, 0.035], radius: 0.04}
  - {link: panda_hand, centre: [0, 0, 0.035], radius: 0.04}
  - {link: panda_hand, centre: [0, 0.04, 0.035], radius: 0.04}
  - {link: panda_hand, centre: [0, 0.08, 0.035], radius: 0.04}
  # panda_leftfinger (placed in its own frame)
  - {link: panda_leftfinger, centre: [0, 0.012, 0.015], radius: 0.015}
  - {link: panda_leftfinger, centre: [0, 0.012, 0.033], radius: 0.013}
  - {link: panda_leftfinger, centre: [0, 0.008, 0.049], radius: 0.012}
  # panda_rightfinger (placed in its own frame)
  - {link: panda_rightfinger, centre: [0, -0.012, 0.015], radius: 0.015}
  - {link: panda_rightfinger, centre: [0, -0.012, 0.033], radius: 0.013}
  - {link: panda_rightfinger, centre: [0, -0.008, 0.049], radius: 0.012}
