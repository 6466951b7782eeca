description: "Fig 7: a 10 N force step in C-X while C-Y holds its position"
rate_hz: 1000
duration_s: 2.0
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
    - {kind: step, before: 0.0, after: 10.0, at: 0.2}
    - {kind: constant, value: 0.0}
  position:
    - {kind: constant, value: 0.0}
    - {kind: constant, value: 0.30}
sim:
  plant: {Kr: 9.0e5}
  surface: {kind: fixed, offset: 0.5962}
