description: "Fig 11: 3-DOF (X, Y, theta) peg-in-hole, 15.9 mm peg, 0.025 mm clearance, no chamfer (Inoue's strategy)"
# `hil run fig11` runs it on the embedded 3-joint rig over CAN FD (hil/taskloop.py; docs/fig11.md);
# `--set hole_offset=M --set hole_tilt=RAD --set seed=N` place one run's true hole and the wrist's
# noise; `--set strategy.phases.NAME.KEY=VALUE` reaches a phase by its name.
# The bus budget of the 3-joint cycle at rate_hz is checked when the file loads.
rate_hz: 1000
duration_s: 20.0
depth_goal: 0.010
# {C}: the NOMINAL hole: origin at its mouth centre in {B} (x, y) and theta = 0 along C-X = B-X,
# C-X along the hole's axis into the block.  The true hole (sim.peg.block_*) may differ (the study).
# The hole sits at y = -l (the link offset), so that at the insertion pose q1 = q3 = 0 and the
# axis is the prismatic joint's: inserting moves q2 alone (docs/fig11.md: a hole at an angle to
# it makes joint 1 stick in its 5.75 N m static friction and the hand pivot about the tip).
frame: {origin: [0.80, -0.153, 0.0], angle: 0.0}
model_geometry: {link_offset: 0.153, tool_length: 0.10}
start: {pose: [-0.004, 0.0, 0.0]}
controller:
  rate_hz: 1000
  # joint-space PID (15a): ~15 Hz position servo on each joint (q3: the 0.05 kg m^2 wrist rotor)
  position: {kp: [20000.0, 20000.0, 450.0], ki: [1000.0, 1000.0, 20.0], kd: [300.0, 300.0, 7.0]}
  # 15b: PI with its limiter (q1, q3: Kfi tau_max = 17 N m/s, the speed of the compliant turn)
  force: {kp: [3.0, 3.0, 3.0], ki: [240.0, 220.0, 240.0], tau_max: [0.07, 0.5, 0.07]}
  tau_limit: [100.0, 200.0, 10.0]
  cond_max: 1000.0
  # the controller's model of this rig: the wrist (8e5 N/m) against the stiff peg contact (1e8 N/m),
  # the 3-joint arm's inertia and friction (sim_node/plant3.py's defaults)
  model: {wrist_stiffness: 8.0e5, surface_stiffness: 1.0e8, hand_mass: 0.58, arm_mass: 6.5,
          joint_inertia: [3.5, 7.26, 0.05], I1_coeffs: [], friction: [5.0, 3.5, 0.3],
          static_friction: [5.75, 4.6, 0.345]}
  stages:
    force_filter: {cutoff_hz: 100.0}
    # the force-DOF damping per task DOF (N s/m, N s/m, N m s/rad)
    damping: {gain: [3000.0, 3000.0, 10.0], crossover_hz: 10.0}
    friction_ff: {band: [0.01, 0.005, 0.01]}
    anti_windup: {integral_limit: [20.0, 50.0, 2.0], position_integral_limit: [20.0, 50.0, 2.0]}
strategy:
  force_filter_hz: 20.0
  phases:
    # 1. free space: to just in front of the face, 2 mm to the -Y side of the nominal hole,
    #    the peg tilted (Inoue: a tilted peg's corner finds the hole; a flat end face cannot)
    - name: approach
      selection: [0, 0, 0]
      target: [-0.0009, -0.0025, 0.035]
      speed: [0.01, 0.01, 0.05]
      exits: [{kind: arrived, for_s: 0.1}]
      timeout_s: 3.0
    # 2. touch the face under force control along the hole's axis
    - name: touch
      selection: [1, 0, 0]
      force: [5.0, 0.0, 0.0]
      accommodation: [1000.0, 0.0, 0.0]
      exits: [{kind: force_above, dof: 0, value: 3.5, for_s: 0.05}]
      timeout_s: 2.0
    # 3. search: slide along the face holding the force until the leading corner drops into
    #    the hole (the tip advances along C-X)
    - name: search
      selection: [1, 0, 0]
      force: [5.0, 0.0, 0.0]
      accommodation: [1000.0, 0.0, 0.0]
      target: [null, 0.0035, null]
      speed: [0.01, 0.001, 0.05]
      exits: [{kind: position_above, dof: 0, value: 0.0001, relative: true, for_s: 0.005}]
      timeout_s: 7.0
    # 4. upright: the corner is in the hole: turn the peg back towards the nominal axis under
    #    position control of theta (Y held), pressing gently along the axis so that the corner
    #    stays in the hole.  The turn stops 0.25 deg short of the nominal axis: a hole tilted
    #    towards the search tilt is then crossed by at most ~0.75 deg while the peg slides in
    #    (turning the peg past the hole's axis at depth is what wedges it: Whitney's bound
    #    c / (mu D) = 0.45 deg); measured on the study's draws (docs/fig11.md)
    - name: upright
      selection: [1, 0, 0]
      force: [2.0, 0.0, 0.0]
      accommodation: [1000.0, 0.0, 0.0]
      relative: true
      target: [null, null, -0.0305]
      speed: [0.01, 0.01, 0.03]
      # done when upright, or as soon as the walls resist the turn (the hole is tilted against
      # {C}: the moment about the tip says the peg has met the hole's axis; the compliant
      # insertion aligns the rest)
      exits: [{kind: arrived, for_s: 0.05},
              {kind: force_above, dof: 2, value: 0.25, for_s: 0.01},
              {kind: force_below, dof: 2, value: -0.25, for_s: 0.01}]
      timeout_s: 3.0
    # 5. insert: force along the axis, zero lateral force and zero moment (compliant in Y, theta)
    - name: insert
      selection: [1, 1, 1]
      force: [4.0, 0.0, 0.0]
      accommodation: [400.0, 0.0, 3.0]
      # no Coulomb feed-forward on q1, q3 here: along force DOFs it follows the measured motion
      # (the surface-velocity estimate), a positive feedback that lets Y and theta drift
      controller: {model: {friction: [0.0, 3.5, 0.0]}}
      exits: [{kind: position_above, dof: 0, value: 0.010}]
      timeout_s: 6.0
    # 6. stop at the depth: hold the pose
    - name: hold
      selection: [0, 0, 0]
      exits: [{kind: after, value: 0.3, goto: done}]
      timeout_s: 1.0
limits: {force_max: 60.0, moment_max: 5.0}
sim:
  peg: {block_x: 0.80, block_y: -0.153, block_angle: 0.0}
study: {runs: 50, seed: 11, offset_max: 0.002, tilt_max: 0.017453292519943295}
