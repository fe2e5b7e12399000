# Your own robot: a 7-DoF arm given as an MJCF file (arm7.xml beside this file), used as it comes.
# tsjax replaces its motors by PD actuators on robot.joints (default gains: critically damped at
# 30 rad/s for each joint's inertia), keeps its joint limits and its contacts with the table
# (sim.limits, sim.contacts: model | off), and learns a joint-space via-point of all 7 joints.
seed: 0
robot:
  model: arm7.xml             # relative to this file; any MJCF (its actuators are replaced)
  site: ee                    # end-effector site (a body name also works)
sim:
  backend: auto              # MuJoCo C on a CPU, MJX on a GPU (sim.backend: mujoco | mjx forces one)
  n_substeps: 4               # physics steps (10 ms) per DMP step (40 ms)
  limits: model
  contacts: model
dmp:
  n_basis: 10
  n_steps: 50
  dt: 0.04
demo:
  kind: minimum_jerk          # or a CSV whose header names the joints (any order and rate)
task:
  joints: [j1, j2, j3, j4, j5, j6, j7]
  start: [0.0, 0.3, 0.0, -1.2, 0.0, 1.2, 0.0]
  goal: [1.2, 0.8, 0.4, -1.6, 0.3, 1.0, 0.5]
  via:
    point: [0.2, 1.1, 0.5, -0.6, -0.2, 1.6, 0.5]   # rad, off the demonstrated path
    time: 1.0
    space: joint
pi2:
  n_rollouts: 10
  n_updates: 100
  noise_units: weights        # as before issue 28; leave both out for a user robot's default:
  noise: 60.0                 # σ in trajectory units, 5 % of the narrowest joint range (0.155 rad)
  temperature: 30.0
