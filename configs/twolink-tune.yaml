# Tuning the proposed controller's gains on the paper's two-link arm over uncertain plants
# (udetask tune configs/twolink-tune.yaml).  The plants: every link's mass and inertia scaled
# independently in [0.6, 1.6] (the inertial plant), the disturbance amplitude A of
# tau_d = A sin(t) in [0, 2], and the start drawn around the paper's (0.235, 0.205) with 2 mm
# standard deviation.  A start close to the box makes the NSDF's gain large there (eq. 7), and
# with Table II's K = 0.01 the closed loop then has a mode too fast for dt = 1e-3 on some
# plants (the step-size check refuses those runs): Table II's gains fail on some of the plants.
# Everything else is configs/twolink.yaml, over 10 s instead of 20 s.
robot:
  urdf: ../robots/twolink.urdf
  end_effector: tip

task:
  axes: [x, z]
  origin: [0.0, 0.0]

reference:
  desired: ["0.2*sin(pi*t)", "0.2*cos(pi*t)"]
  lower: ["0.21 - 0.03*sin(pi*t)", "0.21 - 0.03*cos(pi*t + pi/2)"]   # F_11, F_21
  upper: ["0.21 + 0.03*cos(pi*t)", "0.21 + 0.03*cos(pi*t + pi/2)"]   # F_12, F_22

initial:
  position: [0.235, 0.205]
  seed: [0.0, 2.0]
  velocity: [0.0, 0.0]

plant:
  uncertainty: {type: inertial, mass_scale: 1.0}   # drawn per link below
  disturbance: ["A*sin(t)", "A*sin(t)"]           # τ_d, A drawn below
  torque_limit: [15.0, 5.0]                       # U_m

controller:          # Table II, proposed controller (the config's own gains)
  name: ude
  c1: 40
  c2: 100
  r1: 1
  K: 0.01
  T: 0.014
  ude_input: applied
  mu2_sign: consistent

simulation:
  duration: 10.0
  dt: 0.001
  log_interval: 0.01
  on_violation: stop

metrics:
  max_error_after: 2.0   # Table III's MAX columns are over t > 2 s

parameters:
  A: 1.0

tune:
  seed: 7
  sampler: tpe
  trials: 30
  params:                                  # Table II's values lie inside: they are trial 0
    controller.c1: {low: 5, high: 200, log: true}
    controller.c2: {low: 10, high: 500, log: true}
    controller.K: {low: 0.0002, high: 0.05, log: true}
    controller.T: {low: 0.002, high: 0.05, log: true}
  plants:
    runs: 20
    vary:
      plant.uncertainty.mass_scale: {uniform: [0.6, 1.6], size: joints}
      parameters.A: {uniform: [0.0, 2.0]}
      initial.position: {normal: {mean: [0.235, 0.205], std: 0.002}}
  objective:
    - maximize: ok_rate            # share of the plants ending ok
    - minimize: max_error.q95      # then the 95th percentile over the plants of MAX error
  # constraints: {tau_commanded_max: 2000.0}   # e.g. the commanded torque of every ok plant
