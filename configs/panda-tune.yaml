# Tuning the proposed controller on the 7-DoF Franka Panda (udetask tune configs/panda-tune.yaml):
# the arm and task of configs/panda.yaml over 10 s, on plants whose link masses and inertias
# are scaled independently in [0.7, 1.3] (the inertial plant) and whose disturbance
# amplitude A of tau_d = A sin(t) on the first four joints is drawn in [0, 3].
robot:
  name: panda

task:
  axes: [x, y, z]
  origin: [0.40, 0.0, 0.45]
  posture: {stiffness: 400.0, damping: 40.0}

reference:
  desired: ["0.05*cos(pi*t/2)", "0.1*sin(pi*t/2)", "0.0866*cos(pi*t/2)"]
  lower: ["0.07 - 0.01*sin(pi*t/2)", "0.12 + 0.01*sin(pi*t/3)", "0.105 + 0.01*cos(pi*t/3)"]
  upper: ["0.08 + 0.01*cos(pi*t/3)", "0.125 - 0.01*cos(pi*t/2)", "0.11 - 0.01*sin(pi*t/4)"]

initial:
  position: [0.04, 0.01, 0.0866]
  seed: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]

plant:
  uncertainty: {type: inertial, mass_scale: 1.0}   # drawn per link below
  disturbance: ["A*sin(t)", "A*sin(t)", "A*sin(t)", "A*sin(t)", "0.3*sin(t)", "0.3*sin(t)",
                "0.3*sin(t)"]

controller:
  name: ude      # Table II's gains (the config's own)
  c1: 40
  c2: 100
  K: 0.01
  T: 0.014

parameters:
  A: 1.0

simulation: {duration: 10.0, dt: 0.001, log_interval: 0.01}
metrics: {max_error_after: 2.0}

tune:
  seed: 11
  sampler: tpe
  trials: 20
  params:
    controller.c1: {low: 5, high: 200, log: true}
    controller.c2: {low: 10, high: 500, log: true}
    controller.K: {low: 0.001, high: 0.05, log: true}
    controller.T: {low: 0.002, high: 0.05, log: true}
  plants:
    runs: 10
    vary:
      plant.uncertainty.mass_scale: {uniform: [0.7, 1.3], size: joints}
      parameters.A: {uniform: [0.0, 3.0]}
  objective:
    - maximize: ok_rate
    - minimize: max_error.q95
