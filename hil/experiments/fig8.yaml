description: "Fig 8: hold 5 N in C-X while the surface recedes at 0.65 cm/s (t = 1 to 3 s)"
rate_hz: 1000
duration_s: 4.5
settle_s: 0.5
preset: default
selection: [1, 0]
# Task frame (issue 11): {C} and the surface sit where no axis of {C} is a single joint's action,
# as in the paper ("these coordinates do not align themselves with the action of any single
# manipulator joint"): the hand holds C-Y = 0.30 m at base (0.5962, 0.1675) m, i.e. q1 = 30 deg,
# q2 = 0.60 m, where J = [[-0.168, 0.866], [0.596, 0.500]]: both joints act on C-X (the force
# axis) and on C-Y.  (At base y = 0, the old place, C-X was joint 2's action alone: J11 = 0.)
frame: {origin: [0.0, -0.1325], angle: 0.0}
trajectory:
  force:
    - {kind: constant, value: 5.0}
    - {kind: constant, value: 0.0}
  position:
    - {kind: constant, value: 0.0}
    - {kind: constant, value: 0.30}
sim:
  plant: {Kr: 9.0e5}
  # the X-Y table is numerically controlled: its speed builds up and dies down over 50 ms
  surface: {kind: ramp, offset: 0.5962, ramp_start: 1.0, ramp_end: 3.0, ramp_velocity: 0.0065, ramp_accel_time: 0.05}
