# expect: matrix: all zeros
# a calibration that loads as a file but cannot be right for the wrist's design (issue 10)
bias: [2048.0, 2048.0, 2048.0, 2048.0, 2048.0, 2048.0, 2048.0, 2048.0]
date: '1970-01-01'
fit: null
full_scale: [100.0, 100.0, 100.0, 10.0, 10.0, 10.0]
load_set:
  fit: []
  validation: []
matrix:
- [0.0, 0.0, -0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
- [0.0, 0.0, -0.0, 0.0, -0.0, 0.0, 0.0, 0.0]
- [0.0, 0.0, -0.0, 0.0, 0.0, 0.0, -0.0, 0.0]
- [0.0, -0.0, -0.0, 0.0, 0.0, -0.0, -0.0, -0.0]
- [0.0, -0.0, 0.0, -0.0, -0.0, 0.0, 0.0, -0.0]
- [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
sensor_id: nominal
units: {force: N, moment: N*m}
version: 1
