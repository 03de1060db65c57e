# Sampled-data sweep of the paper's two-link case (udetask campaign configs/twolink-control-sweep.yaml):
# the three controllers at control periods from 1 to 20 ms and measurement-to-torque delays of
# 0, 1 and 2 ms, with 1e-5 rad of encoder noise; the plant is integrated at dt = 1 ms with the
# torque held between control instants.  Everything else is configs/twolink.yaml.
# The paper's two-link case: Wu et al., Robotica 2022, section 4.1, Tables I-II.
# Arm of Table I in the x-z plane (gravity -z); the paper's (y1, y2) are world (x, z) of the tip.
robot:
  urdf: ../robots/twolink.urdf
  end_effector: tip

task:
  axes: [x, z]
  origin: [0.0, 0.0]

reference:
  desired: ["0.2*sin(pi*t)", "0.2*cos(pi*t)"]
  # constraint: -lower_i(t) <= y_i <= upper_i(t), i.e. -F_i1 <= y_i <= F_i2
  lower: ["0.21 - 0.03*sin(pi*t)", "0.21 - 0.03*cos(pi*t + pi/2)"]   # F_11, F_21
  upper: ["0.21 + 0.03*cos(pi*t)", "0.21 + 0.03*cos(pi*t + pi/2)"]   # F_12, F_22

initial:
  position: [0.235, 0.205]   # x1(0); the paper does not give the IK branch:
  seed: [0.0, 2.0]           # the elbow branch with q2 > 0 (the other makes RMS e32 ~10x larger)
  velocity: [0.0, 0.0]       # x2(0) = 0

plant:
  uncertainty: {type: scaled, inertia: 0.9, coriolis: 0.8, gravity: 0.9}  # ΔM0=-0.1M0, ΔC0=-0.2C0, ΔG0=-0.1G0
  disturbance: ["sin(t)", "sin(t)"]                                         # τ_d
  torque_limit: [15.0, 5.0]                                                 # U_m (also the URDF's effort)

controller:          # Table II, proposed controller
  name: ude
  c1: 40
  c2: 100
  r1: 1
  K: 0.01
  T: [0.014, 0.014]
  ude_input: applied     # `commanded` is the literal eq. (34): winds up (paper-notes.md)
  mu2_sign: consistent   # `paper` is the sign printed in eqs. (13), (15)

simulation:
  duration: 20.0
  dt: 0.001
  log_interval: 0.01
  on_violation: continue   # a run that leaves the box is counted, and runs on for its metrics

metrics:
  max_error_after: 2.0   # Table III's MAX columns are over t > 2 s

control:
  noise: {q: 1.0e-5}

campaign:
  controllers: [ude, adaptive_nn, idcsmc]
  vary:
    control.period: {grid: [0.001, 0.002, 0.004, 0.006, 0.008, 0.010, 0.015, 0.020]}
    control.delay: {grid: [0.0, 0.001, 0.002]}
  keep: {worst: 1, metric: max_error, failed: 3}
