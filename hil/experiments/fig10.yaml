description: "Fig 10: a force ramp 2 -> 12 N in C-X (t = 0.5 to 2.5 s) at constant position"
rate_hz: 1000
duration_s: 3.0
settle_s: 0.5
preset: default
selection: [1, 0]
frame: {origin: [0.0, -0.30], angle: 0.0}
trajectory:
  force:
    - {kind: ramp, start_value: 2.0, end_value: 12.0, t0: 0.5, t1: 2.5}
    - {kind: constant, value: 0.0}
  position:
    - {kind: constant, value: 0.0}
    - {kind: constant, value: 0.30}
sim:
  plant: {Kr: 9.0e5}
  surface: {kind: fixed, offset: 0.70}
