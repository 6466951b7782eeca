description: "Issue 12's controller robustness grid on Fig 9: rate x Kr x friction x masses x wrist seed (648 runs)"
# Run it on another experiment with --experiment fig8 (or fig7, fig10); per-rate worst cases with --by rate_hz.
experiment: fig9
record: failures          # keep the MCAP of every point that safe-stopped or lost contact, for hil replay
bounds:
  contact_lost_s: 0.0     # "Fig 9 never out of contact" (issue 12)
axes:
  - {key: rate_hz, values: [120, 250, 500, 1000]}
  - {key: sim.plant.Kr, values: [3.0e5, 9.0e5, 3.0e6]}
  # friction levels (tau_s, tau_c) x 0.7, 1, 1.3 of the experiment's own plant
  - {name: friction, scale: [0.7, 1.0, 1.3], keys: [sim.plant.friction.tau_c, sim.plant.friction.tau_s]}
  # masses and inertias x 0.8, 1, 1.2: the arm's joint-1 inertia I1(q2), its prismatic M2, the hand's M3
  - {name: mass, scale: [0.8, 1.0, 1.2], keys: [sim.plant.I1_coeffs, sim.plant.M2, sim.plant.M3]}
  # the wrist's draw of true sensitivity, bias and noise
  - {key: sim.wrist.seed, name: wrist_seed, range: {start: 0, stop: 5, step: 1}}
