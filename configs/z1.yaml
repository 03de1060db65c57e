# Unitree Z1 (6-DoF arm, gripper locked; example-robot-data): 3-D position task, orientation
# left free, null space held by a posture term.  A smaller tilted circle (r = 0.06 m) inside
# asymmetric, time-varying boxes; the paper's uncertainty and disturbance; the URDF's limits.
robot:
  name: z1

task:
  axes: [x, y, z]
  origin: [0.36, 0.0, 0.38]
  posture: {stiffness: 400.0, damping: 40.0}   # a0 = K_p (q(0) - q) - K_d q̇, τ0 = M a0

reference:
  desired: ["0.03*cos(pi*t/2)", "0.06*sin(pi*t/2)", "0.052*cos(pi*t/2)"]
  lower: ["0.045 - 0.006*sin(pi*t/2)", "0.075 + 0.006*sin(pi*t/3)", "0.065 + 0.006*cos(pi*t/3)"]
  upper: ["0.05 + 0.006*cos(pi*t/3)", "0.078 - 0.006*cos(pi*t/2)", "0.068 - 0.006*sin(pi*t/4)"]

initial:
  position: [0.025, 0.005, 0.052]   # 0.7 cm off y_d(0) = [0.03, 0, 0.052]
  seed: [0.0, 1.5, -1.0, -0.5, 0.0, 0.0]

plant:
  uncertainty: {type: scaled, inertia: 0.9, coriolis: 0.8, gravity: 0.9}
  disturbance: ["sin(t)", "sin(t)", "sin(t)", "0.3*sin(t)", "0.3*sin(t)", "0.1*sin(t)"]

controller:
  name: ude

simulation: {duration: 20.0, dt: 0.001, log_interval: 0.01}
metrics: {max_error_after: 2.0}
