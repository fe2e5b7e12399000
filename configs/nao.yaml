# The paper's task (Fu et al. 2019, Sect. 5): NAO's right arm passes a joint-space via-point.
# Learned joints, in the order of start/goal/via: (RShoulderRoll, RElbowYaw, RElbowRoll) -- the only
# order of the paper's three values that fits NAO V3.3/V4's joint ranges. RShoulderPitch and
# RWristYaw are held at 0.
seed: 0
robot: nao
sim:
  backend: auto              # PD actuators track the DMP in MuJoCo: C on a CPU, MJX on a GPU (kinematic: the DMP is the robot)
  n_substeps: 1               # one 50 ms physics step per DMP step (benchmarks/substeps.py chose it)
dmp:
  forcing: ilwr
  n_basis: 10
  n_steps: 100
  dt: 0.05
demo:
  kind: file
  file: nao_demo.csv          # shipped with the package (tools/make_demos.py made it)
task:
  joints: [RShoulderRoll, RElbowYaw, RElbowRoll]
  start: [0.0705, -0.8054, 1.1137]
  goal: [-0.15, 0.70, 1.46]
  via:
    point: [0.03, 0.15, 1.04]
    time: 2.5                 # not given by the paper: T/2
    space: joint
cost:                         # Eq. 9; the printed acceleration weight is illegible, 1e3 is ours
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
