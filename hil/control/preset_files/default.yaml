# The project's controller: the paper's law (same errors, selection, joint-space laws 15a/15b,
# sum 16) with the stages below, in the order they act; each carries the servo-rate band it is
# tuned for (min_rate_hz <= rate < max_rate_hz).  Why each one and what it measured:
# docs/controller.md.  Ablate one with --set controller.stages.NAME.enabled=false.
description: "the paper's law with damping, force filtering, friction and inertia feed-forward, hold gains, an online contact-stiffness estimate"
rate_hz: 1000
# ~15 Hz joint-space position servo (paper: 460/1650, 1.3/1200, 30/250)
position: {kp: [20000.0, 20000.0], ki: [1000.0, 1000.0], kd: [300.0, 300.0]}
# 15b's PI with a stiffer P now that the damping stage damps the contact mode, and a wider
# limiter (tau'_e integrates at up to Kfi tau_max = 110 N/s on joint 2; paper: 22 N/s)
force: {kp: [3.0, 3.0], ki: [240.0, 220.0], tau_max: [0.02, 0.5]}
stages:
  force_filter: {cutoff_hz: 100.0}
  # 350-600 Hz: keeps the position loop's D term off the wrist-hand mode across C-Y (~210 Hz)
  velocity_filter: {min_rate_hz: 350.0, max_rate_hz: 600.0, cutoff_hz: 100.0}
  # below 600 Hz the 1 kHz gains are unstable: ~6 Hz position servo, integral-only force loop
  gain_set:
    max_rate_hz: 600.0
    position: {kp: [4400.0, 4400.0], ki: [200.0, 200.0], kd: [170.0, 170.0]}
    force: {kp: [0.0, 0.0], ki: [50.0, 50.0], tau_max: [0.004, 0.1]}
  # built, OFF: on the bus stack it did not keep contact at 120 Hz and Fig 9 safe-stopped
  observer: {enabled: false, max_rate_hz: 500.0, weight_input: 10.0, disturbance_walk: 0.3, hand_walk: 1.0e-3}
  # >= 600 Hz: on a surface stiffer than the model the force loop's P drives the wrist-hand mode
  # (~400 Hz at Kr 3e6) into a limit cycle: scale Kfp down while the force rings above 150 Hz.
  # OFF: it keeps Fig 9 in contact at Kr 3e6 but costs the nominal Fig 8 its hold after the stop
  # (0.31 N on the stack vs 0.13 N); the stiffness stage below schedules Kfp on an estimate instead
  governor: {enabled: false, min_rate_hz: 600.0, band_hz: 150.0, level: 0.4, min_scale: 0.33, recover_s: 2.0,
             reference_gate: 0.5, gate_hold_s: 0.3}
  # >= 600 Hz: the contact stiffness along S estimated online (10-60 Hz band of the sensed force and
  # the hand position along S, frozen while the surface moves; prior: controller.model), and the
  # main 15b Kfp scaled down on a surface stiffer than the model (hil/control/stages_adaptive.py)
  stiffness: {min_rate_hz: 600.0, highpass_hz: 10.0, lowpass_hz: 60.0, memory_s: 0.2, min_motion: 1.0e-6,
              deadband: 0.1, exponent: 2.3, min_scale: 0.3}
  # >= 600 Hz, while the surface moves along S (Fig 8's table; hil/control/stages_motion.py): 15b's Kfp
  # at most half the law's and 15a's Kpd halved.  Sliding joints leave the ~60 Hz contact mode to the
  # controller, and 15b's P behind the force filter's lag damps it negatively; the D term passes the
  # encoders' quantum chatter.  The damping below reads its weight (motion_stage)
  motion_gains: {min_rate_hz: 600.0, kp_scale: 0.5, kd_scale: 0.5, speed_low: 0.002, speed_high: 0.004, release_s: 0.05}
  hold: {min_rate_hz: 600.0, kp: [1.0, 1.0], ki: [40.0, 40.0], cutoff_hz: 15.0, error_band: 0.6,
         velocity_band: 0.002, release_s: 0.02}
  # >= 600 Hz: damping along S relative to the surface (stages_adaptive.py: the damping stage's law
  # with the estimated K in its surface-velocity estimate, and on a surface the estimate finds
  # stiff the central-difference velocity, which has no Nyquist-rate encoder chatter to drive the
  # hand mode that the surface puts near 400 Hz)
  # while the surface moves the damping x 0.65, x (K / K0)^1.3 on a surface the estimate finds stiffer
  damping: {kind: damping_adaptive, min_rate_hz: 600.0, gain: [3000.0, 0.0], crossover_hz: 15.0,
            velocity_average: 2, average_from_scale: 0.6, motion_stage: motion_gains, motion_gain_scale: 0.65,
            motion_stiffness_exponent: 1.3}
  # 180-600 Hz: damping along S on the encoder velocity through a washout
  washout: {min_rate_hz: 180.0, max_rate_hz: 600.0, gain: [300.0, 0.0], washout_hz: 2.0}
  # below 180 Hz the servo's ~1-sample lag puts the contact mode (25-50 Hz over Kr 3e5-3e6)
  # 80-150 deg behind, where velocity feedback no longer damps it; the position along S through
  # two washouts (a steady ramp passes), fed back positively, is in damping phase over that band
  washout_slow: {kind: washout, max_rate_hz: 180.0, signal: position, order: 2, gain: [-20000.0, 0.0],
                 washout_hz: 4.0}
  inertia_ff: {}
  friction_ff: {min_rate_hz: 180.0, band: [0.01, 0.005]}
  # below 180 Hz 15% over the model's Coulomb friction: with the integral-only force loop a joint
  # friction above the model's (x1.3 on the grid) lets Fig 9 bounce at Kr 9e5 (3 of 15 subset
  # points); 15% more than the model costs the nominal Fig 9 0.06 mm of C-Y RMS (0.21 -> 0.27 mm)
  friction_ff_slow: {kind: friction_ff, max_rate_hz: 180.0, band: [0.01, 0.005], scale: 1.15}
  anti_windup: {integral_limit: [20.0, 50.0], position_integral_limit: [20.0, 50.0]}
