description: "The sweep tests' study: 8 short lockstep Fig 7 runs at 1 kHz"
experiment: fig7
set: [duration_s=0.3, settle_s=0.2]
axes:
  - {key: sim.plant.Kr, values: [3.0e5, 9.0e5]}
  - {name: friction, scale: [0.8, 1.2], keys: [sim.plant.friction.tau_c, sim.plant.friction.tau_s]}
  - {key: sim.wrist.seed, name: seed, range: {start: 0, stop: 1, step: 1}}
