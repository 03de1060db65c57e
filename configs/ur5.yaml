# Universal Robots UR5 (6-DoF, example-robot-data): 3-D position task, orientation left free,
# the 3-D null space held by a joint posture term.  Tilted circle inside asymmetric,
# time-varying boxes; the paper's uncertainty and disturbance; the URDF's effort limits.
robot:
  name: ur5

task:
  axes: [x, y, z]
  origin: [0.45, 0.10, 0.40]
  posture: {stiffness: 400.0, damping: 40.0}

reference:
  desired: ["0.05*cos(pi*t/2)", "0.1*sin(pi*t/2)", "0.0866*cos(pi*t/2)"]
  lower: ["0.07 - 0.01*sin(pi*t/2)", "0.12 + 0.01*sin(pi*t/3)", "0.105 + 0.01*cos(pi*t/3)"]
  upper: ["0.08 + 0.01*cos(pi*t/3)", "0.125 - 0.01*cos(pi*t/2)", "0.11 - 0.01*sin(pi*t/4)"]

initial:
  position: [0.04, 0.01, 0.0866]  # 1.4 cm off y_d(0)
  seed: [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]

plant:
  uncertainty: {type: scaled, inertia: 0.9, coriolis: 0.8, gravity: 0.9}
  disturbance: ["sin(t)", "sin(t)", "sin(t)", "0.3*sin(t)", "0.3*sin(t)", "0.3*sin(t)"]

controller:
  name: ude

simulation: {duration: 20.0, dt: 0.001, log_interval: 0.01}
metrics: {max_error_after: 2.0}
