# SO-ARM100 (5-DoF with its jaw locked, example-robot-data): 3-D position task.
# A tilted circle of radius 0.03 m inside asymmetric, time-varying boxes (the recipe of
# configs/ur5.yaml, sized to the arm's reach), the paper's uncertainty, a disturbance sized to
# the joints, and the null-space posture at the acceleration level.
# The URDF's 10 N m efforts are far above the arm's servos (about 3 N m stall): 3 N m here.
# Its URDF velocity limits are 1 rad/s.
robot:
  name: so100
  # the gripper body, on the wrist-roll axis: the roll then lies in the null space, held by the
  # posture (with the moving jaw's frame the roll is part of the task and spins past 1 rad/s)
  end_effector: gripper_body

task:
  axes: [x, y, z]
  origin: [0.0, -0.20, 0.15]
  posture: {stiffness: 400.0, damping: 40.0}   # a0 = K_p (q(0) - q) - K_d q̇, τ0 = M a0

reference:
  desired: ["0.015*cos(pi*t/2)", "0.03*sin(pi*t/2)", "0.02598*cos(pi*t/2)"]
  lower: ["0.021 - 0.003*sin(pi*t/2)", "0.036 + 0.003*sin(pi*t/3)",
          "0.0315 + 0.003*cos(pi*t/3)"]
  upper: ["0.024 + 0.003*cos(pi*t/3)", "0.0375 - 0.003*cos(pi*t/2)",
          "0.033 - 0.003*sin(pi*t/4)"]

initial:
  position: [0.012, 0.003, 0.02598]   # 0.3 cm off y_d(0)
  seed: [0.0, 1.5, -1.5, 0.3, 0.0]

plant:
  uncertainty: {type: scaled, inertia: 0.9, coriolis: 0.8, gravity: 0.9}
  disturbance: ["0.1*sin(t)", "0.1*sin(t)", "0.1*sin(t)", "0.005*sin(t)", "0.005*sin(t)"]
  torque_limit: 3.0

controller:
  name: ude

simulation: {duration: 20.0, dt: 0.001, log_interval: 0.01}
metrics: {max_error_after: 2.0}
