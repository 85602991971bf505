# mobile_ur5: a box base on a planar joint (x, y, yaw) carrying the UR5. The arm's 33 body spheres
# were fitted to its collision meshes by `torchsgfp spheres` (sphere_tolerance 0.04 m: no sphere
# sticks out of its link by more than that); the fit's 62 spheres on the base box were replaced by
# 16 placed by hand. Centres are in each link's frame, metres.
# self_collision_ignore: set by hand, not the default rule (never-touching link pairs; sphere pairs
# touching at the middle of the joint limits allowed that overlap): these 4 cm spheres overlap
# across the arm's 1.2 cm joint gaps, the overlap changes as the joints turn, and the box's
# spheres stick out 4 cm under the upper arm, so these link pairs are not checked at all (real
# contacts of them go unseen; the shipped robots/ur5.yaml has 1 cm spheres and checks them).
type: urdf
urdf: mobile_ur5.urdf
workspace_dim: 3
surface_points: 6
sphere_tolerance: 0.04
self_collision_ignore:
  - [base_footprint, upper_arm_link]
  - [base_link, upper_arm_link]
  - [forearm_link, wrist_2_link]
  - [wrist_1_link, wrist_3_link]
spheres:
  # base_footprint: placed by hand, a 4 x 4 grid over the 0.6 x 0.5 x 0.3 m box (every point of
  # the box is covered; the spheres stick out by up to 4 cm, and clear the floor by 6 cm)
  - {link: base_footprint, centre: [-0.225, -0.1875, 0.25], radius: 0.19}
  - {link: base_footprint, centre: [-0.225, -0.0625, 0.25], radius: 0.19}
  - {link: base_footprint, centre: [-0.225, 0.0625, 0.25], radius: 0.19}
  - {link: base_footprint, centre: [-0.225, 0.1875, 0.25], radius: 0.19}
  - {link: base_footprint, centre: [-0.075, -0.1875, 0.25], radius: 0.19}
  - {link: base_footprint, centre: [-0.075, -0.0625, 0.25], radius: 0.19}
  - {link: base_footprint, centre: [-0.075, 0.0625, 0.25], radius: 0.19}
  - {link: base_footprint, centre: [-0.075, 0.1875, 0.25], radius: 0.19}
  - {link: base_footprint, centre: [0.075, -0.1875, 0.25], radius: 0.19}
  - {link: base_footprint, centre: [0.075, -0.0625, 0.25], radius: 0.19}
  - {link: base_footprint, centre: [0.075, 0.0625, 0.25], radius: 0.19}
  - {link: base_footprint, centre: [0.075, 0.1875, 0.25], radius: 0.19}
  - {link: base_footprint, centre: [0.225, -0.1875, 0.25], radius: 0.19}
  - {link: base_footprint, centre: [0.225, -0.0625, 0.25], radius: 0.19}
  - {link: base_footprint, centre: [0.225, 0.0625, 0.25], radius: 0.19}
  - {link: base_footprint, centre: [0.225, 0.1875, 0.25], radius: 0.19}
  # base_link
  - {link: base_link, centre: [-0.03875, -0.00224, 0.00877], radius: 0.05177}
  - {link: base_link, centre: [0.00064, -0.06635, 0.00524], radius: 0.04744}
  - {link: base_link, centre: [0.00379, 0.04759, 0.00857], radius: 0.05127}
  - {link: base_link, centre: [0.04772, -0.00103, 0.00911], radius: 0.05101}
  - {link: base_link, centre: [-0.03815, 0.02158, 0.0152], radius: 0.0458}
  - {link: base_link, centre: [0.00331, -0.04616, 0.00868], radius: 0.05168}
  - {link: base_link, centre: [-0.02369, -0.04526, 0.00902], radius: 0.04821}
  # shoulder_link
  - {link: shoulder_link, centre: [-0.00146, -0.01478, 0.04452], radius: 0.05491}
  - {link: shoulder_link, centre: [0.00739, 0.02763, -0.00271], radius: 0.08287}
  - {link: shoulder_link, centre: [0.01041, 0.00191, -0.0172], radius: 0.0869}
  - {link: shoulder_link, centre: [-0.03903, 0.00942, 0.01646], radius: 0.05843}
  # upper_arm_link
  - {link: upper_arm_link, centre: [-0.00571, -0.01828, 0.41038], radius: 0.08692}
  - {link: upper_arm_link, centre: [-0.00125, 0.00269, 0.03064], radius: 0.07985}
  - {link: upper_arm_link, centre: [0.00132, -0.00329, 0.19587], radius: 0.0863}
  - {link: upper_arm_link, centre: [-0.00331, 0.00758, 0.31207], radius: 0.0816}
  - {link: upper_arm_link, centre: [-0.00712, -0.02182, -0.00388], radius: 0.08338}
  - {link: upper_arm_link, centre: [0.00431, -0.00334, 0.12861], radius: 0.0845}
  - {link: upper_arm_link, centre: [0.01139, 0.04488, 0.44428], radius: 0.05396}
  - {link: upper_arm_link, centre: [-0.00438, -0.00211, 0.39752], radius: 0.08301}
  - {link: upper_arm_link, centre: [0.00719, 0.04468, -0.00617], radius: 0.05264}
  - {link: upper_arm_link, centre: [-0.01223, 0.04942, 0.00271], radius: 0.05232}
  # forearm_link
  - {link: forearm_link, centre: [0.00105, 0.00778, 0.38075], radius: 0.07284}
  - {link: forearm_link, centre: [-0.00025, 0.01535, 0.02352], radius: 0.07914}
  - {link: forearm_link, centre: [-0.00046, -0.00019, 0.21308], radius: 0.07646}
  - {link: forearm_link, centre: [0.00466, 0.00836, 0.13271], radius: 0.06726}
  - {link: forearm_link, centre: [0.00949, 0.00565, 0.30424], radius: 0.066}
  - {link: forearm_link, centre: [0.00691, 0.02362, -0.00174], radius: 0.07088}
  - {link: forearm_link, centre: [0.00979, -0.04375, 0.39677], radius: 0.05339}
  # wrist_1_link
  - {link: wrist_1_link, centre: [-0.00093, 0.08395, 0.0033], radius: 0.06767}
  - {link: wrist_1_link, centre: [0.01719, 0.11553, -0.03564], radius: 0.04953}
  # wrist_2_link
  - {link: wrist_2_link, centre: [-0.00189, 0.00808, 0.08552], radius: 0.07208}
  - {link: wrist_2_link, centre: [0.00221, -0.04292, 0.11494], radius: 0.054}
  # wrist_3_link
  - {link: wrist_3_link, centre: [0.00152, 0.05298, 0.00037], radius: 0.04566}
