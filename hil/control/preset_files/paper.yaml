# The paper's controller: eqs (12)-(16) and Appendix A's gains exactly as printed, 60 Hz servo,
# raw finite-difference velocity, no stages.  Kept as the paper's reference; never tuned.
description: "Raibert & Craig (1981): eqs (12)-(16), Appendix A gains, no additions"
rate_hz: 60
position: {kp: [460.0, 1650.0], ki: [1.3, 1200.0], kd: [30.0, 250.0]}
force: {kp: [0.4, 0.3], ki: [240.0, 220.0], tau_max: [0.004, 0.1]}
stages: {}
