description: "Fig 8: hold 5 N in C-X while the surface recedes at 0.65 cm/s (t = 1 to 3 s)"
rate_hz: 1000
duration_s: 4.5
settle_s: 0.5
preset: default
selection: [1, 0]
frame: {origin: [0.0, -0.30], angle: 0.0}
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
  surface: {kind: ramp, offset: 0.70, ramp_start: 1.0, ramp_end: 3.0, ramp_velocity: 0.0065, ramp_accel_time: 0.05}
