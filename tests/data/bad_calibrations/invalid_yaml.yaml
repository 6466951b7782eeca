# expect-anywhere: invalid YAML
matrix: [[1, 2
bias: {
