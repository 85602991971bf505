# VAMP's published Franka Panda sphere model (59 spheres), numbers only, kept as data for the
# comparison in experiments/fit_spheres.py; not a robot description to plan with.
# Source: github.com/KavrakiLab/vamp, resources/panda/panda_spherized.urdf, commit
# f067ade1e725ac170cec4cc8715b037aafae0266 (Apache-2.0): each <collision><sphere radius> with its
# <origin xyz>, in the link frames of the standard Panda URDF (the same joint origins as
# franka_panda/panda.urdf here).
spheres:
  - {link: panda_link0, centre: [0.0, 0.0, 0.05], radius: 0.08}
  - {link: panda_link1, centre: [0.0, -0.08, 0.0], radius: 0.06}
  - {link: panda_link1, centre: [0.0, -0.03, 0.0], radius: 0.06}
  - {link: panda_link1, centre: [0.0, 0.0, -0.12], radius: 0.06}
  - {link: panda_link1, centre: [0.0, 0.0, -0.17], radius: 0.06}
  - {link: panda_link2, centre: [0.0, 0.0, 0.03], radius: 0.06}
  - {link: panda_link2, centre: [0.0, 0.0, 0.08], radius: 0.06}
  - {link: panda_link2, centre: [0.0, -0.12, 0.0], radius: 0.06}
  - {link: panda_link2, centre: [0.0, -0.17, 0.0], radius: 0.06}
  - {link: panda_link3, centre: [0.0, 0.0, -0.1], radius: 0.06}
  - {link: panda_link3, centre: [0.0, 0.0, -0.06], radius: 0.05}
  - {link: panda_link3, centre: [0.08, 0.06, 0.0], radius: 0.055}
  - {link: panda_link3, centre: [0.08, 0.02, 0.0], radius: 0.055}
  - {link: panda_link4, centre: [-0.08, 0.095, 0.0], radius: 0.06}
  - {link: panda_link4, centre: [0.0, 0.0, 0.02], radius: 0.055}
  - {link: panda_link4, centre: [0.0, 0.0, 0.06], radius: 0.055}
  - {link: panda_link4, centre: [-0.08, 0.06, 0.0], radius: 0.055}
  - {link: panda_link5, centre: [0.0, 0.055, 0.0], radius: 0.06}
  - {link: panda_link5, centre: [0.0, 0.075, 0.0], radius: 0.06}
  - {link: panda_link5, centre: [0.0, 0.0, -0.22], radius: 0.06}
  - {link: panda_link5, centre: [0.0, 0.05, -0.18], radius: 0.05}
  - {link: panda_link5, centre: [0.01, 0.08, -0.14], radius: 0.025}
  - {link: panda_link5, centre: [0.01, 0.085, -0.11], radius: 0.025}
  - {link: panda_link5, centre: [0.01, 0.09, -0.08], radius: 0.025}
  - {link: panda_link5, centre: [0.01, 0.095, -0.05], radius: 0.025}
  - {link: panda_link5, centre: [-0.01, 0.08, -0.14], radius: 0.025}
  - {link: panda_link5, centre: [-0.01, 0.085, -0.11], radius: 0.025}
  - {link: panda_link5, centre: [-0.01, 0.09, -0.08], radius: 0.025}
  - {link: panda_link5, centre: [-0.01, 0.095, -0.05], radius: 0.025}
  - {link: panda_link6, centre: [0.0, 0.0, 0.0], radius: 0.05}
  - {link: panda_link6, centre: [0.08, -0.01, 0.0], radius: 0.05}
  - {link: panda_link6, centre: [0.08, 0.035, 0.0], radius: 0.052}
  - {link: panda_link7, centre: [0.0, 0.0, 0.07], radius: 0.05}
  - {link: panda_link7, centre: [0.02, 0.04, 0.08], radius: 0.025}
  - {link: panda_link7, centre: [0.04, 0.02, 0.08], radius: 0.025}
  - {link: panda_link7, centre: [0.04, 0.06, 0.085], radius: 0.02}
  - {link: panda_link7, centre: [0.06, 0.04, 0.085], radius: 0.02}
  - {link: panda_hand, centre: [0.0, -0.075, 0.01], radius: 0.028}
  - {link: panda_hand, centre: [0.0, -0.045, 0.01], radius: 0.028}
  - {link: panda_hand, centre: [0.0, -0.015, 0.01], radius: 0.028}
  - {link: panda_hand, centre: [0.0, 0.015, 0.01], radius: 0.028}
  - {link: panda_hand, centre: [0.0, 0.045, 0.01], radius: 0.028}
  - {link: panda_hand, centre: [0.0, 0.075, 0.01], radius: 0.028}
  - {link: panda_hand, centre: [0.0, -0.075, 0.03], radius: 0.026}
  - {link: panda_hand, centre: [0.0, -0.045, 0.03], radius: 0.026}
  - {link: panda_hand, centre: [0.0, -0.015, 0.03], radius: 0.026}
  - {link: panda_hand, centre: [0.0, 0.015, 0.03], radius: 0.026}
  - {link: panda_hand, centre: [0.0, 0.045, 0.03], radius: 0.026}
  - {link: panda_hand, centre: [0.0, 0.075, 0.03], radius: 0.026}
  - {link: panda_hand, centre: [0.0, -0.075, 0.05], radius: 0.024}
  - {link: panda_hand, centre: [0.0, -0.045, 0.05], radius: 0.024}
  - {link: panda_hand, centre: [0.0, -0.015, 0.05], radius: 0.024}
  - {link: panda_hand, centre: [0.0, 0.015, 0.05], radius: 0.024}
  - {link: panda_hand, centre: [0.0, 0.045, 0.05], radius: 0.024}
  - {link: panda_hand, centre: [0.0, 0.075, 0.05], radius: 0.024}
  - {link: panda_leftfinger, centre: [0.0, 0.015, 0.022], radius: 0.012}
  - {link: panda_leftfinger, centre: [0.0, 0.008, 0.044], radius: 0.012}
  - {link: panda_rightfinger, centre: [0.0, -0.015, 0.022], radius: 0.012}
  - {link: panda_rightfinger, centre: [0.0, -0.008, 0.044], radius: 0.012}
