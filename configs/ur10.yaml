# Universal Robots UR10 (6-DoF, example-robot-data): 3-D position task, orientation free.
# A tilted circle of radius 0.1 m inside asymmetric, time-varying boxes (the recipe of
# configs/ur5.yaml, sized to the arm's reach), the paper's uncertainty, a disturbance sized to
# the joints, and the null-space posture at the acceleration level.
robot:
  name: ur10

task:
  axes: [x, y, z]
  origin: [0.70, 0.20, 0.60]
  posture: {stiffness: 400.0, damping: 40.0}   # a0 = K_p (q(0) - q) - K_d q̇, τ0 = M a0

reference:
  desired: ["0.05*cos(pi*t/2)", "0.1*sin(pi*t/2)", "0.0866*cos(pi*t/2)"]
  lower: ["0.07 - 0.01*sin(pi*t/2)", "0.12 + 0.01*sin(pi*t/3)",
          "0.105 + 0.01*cos(pi*t/3)"]
  upper: ["0.08 + 0.01*cos(pi*t/3)", "0.125 - 0.01*cos(pi*t/2)",
          "0.11 - 0.01*sin(pi*t/4)"]

initial:
  position: [0.04, 0.01, 0.0866]   # 1 cm off y_d(0)
  seed: [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]

plant:
  uncertainty: {type: scaled, inertia: 0.9, coriolis: 0.8, gravity: 0.9}
  disturbance: ["sin(t)", "sin(t)", "sin(t)", "0.3*sin(t)", "0.3*sin(t)", "0.3*sin(t)"]

controller:
  name: ude

simulation: {duration: 20.0, dt: 0.001, log_interval: 0.01}
metrics: {max_error_after: 2.0}
