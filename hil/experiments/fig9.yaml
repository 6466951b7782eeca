description: "Fig 9: eq (17) sinusoid in C-Y with the 10 -> 20 N force step in C-X"
rate_hz: 1000
duration_s: 2.667
settle_s: 0.5
preset: default
selection: [1, 0]
# Task frame: the 60 cm sweep of C-Y (base y -0.30 -> +0.30 m at base x = 0.70 m) moves the arm
# through many configurations; none of them holds C-X or C-Y on a single joint for more than an
# instant (J11 = 0 only as the hand crosses base y = 0, J22 = 0 only at base y = -0.153 m), so
# this frame keeps the paper's "coordinates [that] do not align ... with any single joint".
frame: {origin: [0.0, -0.30], angle: 0.0}
trajectory:
  force:
    - kind: step
      before: 10.0
      after: 20.0
      at: 1.0
    - {kind: constant, value: 0.0}
  position:
    - {kind: constant, value: 0.0}
    - kind: sinusoid          # C-Y = 0.30 - 0.30 cos(0.75 pi t) m, eq (17b)
      offset: 0.30
      amplitude: -0.30
      omega: 2.356194490192345
sim:
  plant: {Kr: 9.0e5}
  surface: {kind: fixed, offset: 0.70}
