# A 4-DOF SCARA arm (revolute, revolute, prismatic, revolute) carries its tool tip through a
# task-space via-point: the end-effector site must be at a 3-D point (metres) at t = 2.5 s.
# The robot is simulated in MuJoCo (C on a CPU, MJX on a GPU): PD actuators track the DMP's joint references.
# Learning in two spaces: two phases of 50 PI² updates with a basis refit between them.
seed: 0
robot: scara
sim:
  backend: auto              # MuJoCo C on a CPU, MJX on a GPU (sim.backend: mujoco | mjx forces one)
  n_substeps: 1               # physics steps per DMP step: one of 50 ms (benchmarks/substeps.py chose it)
dmp:
  forcing: ilwr
  n_basis: 10
  n_steps: 100
  dt: 0.05
demo:
  kind: file
  file: scara_demo.csv        # shipped with the package (tools/make_demos.py made it)
task:
  joints: [j1, j2, j3, j4]
  start: [-0.8, 1.2, 0.05, 0.0]
  goal: [0.9, -0.6, 0.15, 1.0]
  via:
    point: [0.45, 0.15, 0.08] # tool tip, world frame, metres; off the demonstrated path
    time: 2.5
    space: task
cost:
  acc: 1.0e+3
  force: 1.0
  via: 1.0e+10
  terminal: 1.0e+3
pi2:
  method: pi2
  n_rollouts: 10
  n_updates: 100
  noise: 20.0
  schedule: exponential
  decay: 0.98
twospace:
  n_phases: 2                 # 50 updates of PI² (weight space), the basis refit (basis space), 50 more
