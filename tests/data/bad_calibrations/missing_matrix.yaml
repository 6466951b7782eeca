# expect: matrix: missing
version: 1
sensor_id: nominal
date: '1970-01-01'
units: {force: N, moment: N*m}
full_scale: [100.0, 100.0, 100.0, 10.0, 10.0, 10.0]
bias: [2048.0, 2048.0, 2048.0, 2048.0, 2048.0, 2048.0, 2048.0, 2048.0]
fit: null
load_set:
  fit: []
  validation: []
