# Universal Robots UR3 (6-DoF, example-robot-data): 3-D position task, orientation free.
# A tilted circle of radius 0.05 m inside asymmetric, time-varying boxes (the recipe of
# configs/ur5.yaml, sized to the arm's reach), the paper's uncertainty, a disturbance sized to
# the joints, and the null-space posture at the acceleration level.
# The data's UR3 carries UR10-size efforts (330 N m at the base); they are the limits here.
robot:
  name: ur3

task:
  axes: [x, y, z]
  origin: [0.25, 0.10, 0.25]
  posture: {stiffness: 400.0, damping: 40.0}   # a0 = K_p (q(0) - q) - K_d q̇, τ0 = M a0

reference:
  desired: ["0.025*cos(pi*t/2)", "0.05*sin(pi*t/2)", "0.0433*cos(pi*t/2)"]
  lower: ["0.035 - 0.005*sin(pi*t/2)", "0.06 + 0.005*sin(pi*t/3)",
          "0.0525 + 0.005*cos(pi*t/3)"]
  upper: ["0.04 + 0.005*cos(pi*t/3)", "0.0625 - 0.005*cos(pi*t/2)",
          "0.055 - 0.005*sin(pi*t/4)"]

initial:
  position: [0.02, 0.005, 0.0433]   # 0.5 cm off y_d(0)
  seed: [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]

plant:
  uncertainty: {type: scaled, inertia: 0.9, coriolis: 0.8, gravity: 0.9}
  disturbance: ["sin(t)", "sin(t)", "sin(t)", "0.3*sin(t)", "0.3*sin(t)", "0.3*sin(t)"]

controller:
  name: ude

simulation: {duration: 20.0, dt: 0.001, log_interval: 0.01}
metrics: {max_error_after: 2.0}
