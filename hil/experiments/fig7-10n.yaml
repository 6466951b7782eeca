description: "Fig 7: a 10 N force step in C-X while C-Y holds its position"
rate_hz: 1000
duration_s: 2.0
settle_s: 0.5
preset: default
selection: [1, 0]
frame: {origin: [0.0, -0.30], angle: 0.0}
trajectory:
  force:
    - {kind: step, before: 0.0, after: 10.0, at: 0.2}
    - {kind: constant, value: 0.0}
  position:
    - {kind: constant, value: 0.0}
    - {kind: constant, value: 0.30}
sim:
  plant: {Kr: 9.0e5}
  surface: {kind: fixed, offset: 0.70}
