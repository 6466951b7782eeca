description: "Fig 8 force-loop gains: the force PI's kp x ki scaled about the preset (25 runs)"
# hil sweep fig8-gains --plot max_err_moving_N --x force_kp --y force_ki   draws the heat map
experiment: fig8
preset: default
bounds:
  max_err_moving_N: 1.0   # issue 12 at 120 Hz; the 1 kHz target is 0.5 N
  contact_lost_s: 0.0
axes:
  - {name: force_kp, scale: {range: {start: 0.5, stop: 2.0, num: 5, spacing: log}}, keys: [controller.force.kp]}
  - {name: force_ki, scale: {range: {start: 0.25, stop: 4.0, num: 5, spacing: log}}, keys: [controller.force.ki]}
