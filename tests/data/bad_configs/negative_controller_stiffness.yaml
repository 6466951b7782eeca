# expect: controller.model.surface_stiffness: must be finite and > 0
rate_hz: 1000
controller: {model: {surface_stiffness: -4.0e5}}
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
  surface: {kind: fixed, offset: 0.70}
