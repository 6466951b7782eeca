description: "Fig 11 peg-in-hole: the true hole's offset x tilt against {C} (15 runs on the bus path)"
# hil sweep fig11-holes --plot time_to_depth_s --x hole_offset --y hole_tilt   draws the heat map
# (the seeded 50-run study of the acceptance: bench/fig11_study.py --bus; docs/fig11.md)
experiment: fig11
bounds:
  max_wall_pen_um: 2.5          # 10 % of the 25 um clearance
  peak_sensed_force_N: 60.0
  longest_jam_s: 1.0
axes:
  - {name: hole_offset, values: [-0.0019, -0.001, 0.0, 0.001, 0.0019], keys: [hole_offset]}
  - {name: hole_tilt, values: [-0.0157, 0.0, 0.0157], keys: [hole_tilt]}
