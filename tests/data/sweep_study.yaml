description: "The sweep tests' study: 8 short lockstep Fig 7 runs"
experiment: fig7
set: [duration_s=0.3, settle_s=0.2]
axes:
  - {key: rate_hz, values: [500, 1000]}
  - {key: sim.plant.Kr, values: [3.0e5, 9.0e5]}
  - {key: sim.wrist.seed, name: seed, range: {start: 0, stop: 1, step: 1}}
