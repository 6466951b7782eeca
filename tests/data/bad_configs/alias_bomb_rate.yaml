# expect-anywhere: expands to more than 100000 values
description: "bad input corpus: one defect per file (see the comment)"
duration_s: 0.2
settle_s: 0.1
selection: [1, 0]
frame: {origin: [0.0, -0.30], angle: 0.0}
trajectory:
  force:
    - {kind: step, before: 0.0, after: 5.0, at: 0.2}
    - {kind: constant, value: 0.0}
  position:
    - {kind: constant, value: 0.0}
    - {kind: constant, value: 0.30}
sim:
  plant: {Kr: 9.0e5}
  start: {preload: 0.0}
  surface: {kind: fixed, offset: 0.70}

# billion laughs
x-anchors: &x
  l0: &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]
  l1: &l1 [*l0, *l0, *l0, *l0, *l0, *l0, *l0, *l0, *l0]
  l2: &l2 [*l1, *l1, *l1, *l1, *l1, *l1, *l1, *l1, *l1]
  l3: &l3 [*l2, *l2, *l2, *l2, *l2, *l2, *l2, *l2, *l2]
  l4: &l4 [*l3, *l3, *l3, *l3, *l3, *l3, *l3, *l3, *l3]
  l5: &l5 [*l4, *l4, *l4, *l4, *l4, *l4, *l4, *l4, *l4]
  l6: &l6 [*l5, *l5, *l5, *l5, *l5, *l5, *l5, *l5, *l5]
  l7: &l7 [*l6, *l6, *l6, *l6, *l6, *l6, *l6, *l6, *l6]
  l8: &l8 [*l7, *l7, *l7, *l7, *l7, *l7, *l7, *l7, *l7]
rate_hz: *x
