# expect-anywhere: expected a mapping
- 1
- 2
