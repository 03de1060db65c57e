# Monte Carlo campaign on the paper's two-link case (udetask campaign configs/twolink-montecarlo.yaml):
# 200 plants, each run with the three controllers (600 runs).  Each plant draws
#   * every link's mass and inertia scale independently in [0.7, 1.3] (the inertial plant:
#     a physically consistent perturbation of the URDF, integrated by ABA);
#   * the disturbance amplitude A of tau_d = A sin(t) in [0, 2] (the paper: A = 1);
#   * the initial end-effector position around the paper's (0.235, 0.205), std 1 mm.
# Everything else is configs/twolink.yaml.  Run i's draws come from (campaign.seed, i) alone.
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
  uncertainty: {type: inertial, mass_scale: 0.9}   # drawn per link below
  disturbance: ["A*sin(t)", "A*sin(t)"]           # τ_d, A drawn below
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
  on_violation: continue   # a run that leaves the box is counted as failed, but runs on to give its metrics

metrics:
  max_error_after: 2.0   # Table III's MAX columns are over t > 2 s

parameters:
  A: 1.0                     # the disturbance amplitude (the paper's 1)

campaign:
  runs: 200
  seed: 2022
  controllers: [ude, adaptive_nn, idcsmc]
  vary:
    plant.uncertainty.mass_scale: {uniform: [0.7, 1.3], size: joints}   # one scale per link
    parameters.A: {uniform: [0.0, 2.0]}
    initial.position: {normal: {mean: [0.235, 0.205], std: 0.001}}
  keep: {worst: 3, metric: max_error, failed: 10}
