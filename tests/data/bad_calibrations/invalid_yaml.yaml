# expect-anywhere: not valid YAML
matrix: [[1, 2
bias: {
