# expect: sim.faults.stuck_value: must be an integer in [0, 4095]
rate_hz: 1000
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
  faults: {stuck_gauge: 2, stuck_value: 99999999}
