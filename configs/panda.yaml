# Franka Emika Panda (7-DoF, example-robot-data): 3-D position task, orientation left free and
# the 4-D null space held by a joint posture term.  Circle of radius 0.1 m in a plane tilted
# 60 degrees from horizontal, inside asymmetric, time-varying boxes; the paper's uncertainty
# and disturbance; the URDF's effort limits (87 N m for joints 1-4, 12 N m for 5-7).
robot:
  name: panda             # fingers are locked at 0 (see `udetask robots`)

task:
  axes: [x, y, z]
  origin: [0.40, 0.0, 0.45]       # centre of the circle, world frame
  posture: {stiffness: 400.0, damping: 40.0}   # a0 = K_p (q(0) - q) - K_d q̇, τ0 = M a0 through Nᵀ

reference:
  # y_d = 0.1 [0.5 cos wt, sin wt, 0.866 cos wt], w = pi/2
  desired: ["0.05*cos(pi*t/2)", "0.1*sin(pi*t/2)", "0.0866*cos(pi*t/2)"]
  lower: ["0.07 - 0.01*sin(pi*t/2)", "0.12 + 0.01*sin(pi*t/3)", "0.105 + 0.01*cos(pi*t/3)"]
  upper: ["0.08 + 0.01*cos(pi*t/3)", "0.125 - 0.01*cos(pi*t/2)", "0.11 - 0.01*sin(pi*t/4)"]

initial:
  position: [0.04, 0.01, 0.0866]  # 1.4 cm off y_d(0) = [0.05, 0, 0.0866]
  seed: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]   # the Panda's "ready" posture

plant:
  uncertainty: {type: scaled, inertia: 0.9, coriolis: 0.8, gravity: 0.9}
  disturbance: ["sin(t)", "sin(t)", "sin(t)", "sin(t)", "0.3*sin(t)", "0.3*sin(t)", "0.3*sin(t)"]
  # torque_limit: the URDF's effort limits

controller:
  name: ude      # Table II's gains

simulation: {duration: 20.0, dt: 0.001, log_interval: 0.01}
metrics: {max_error_after: 2.0}
