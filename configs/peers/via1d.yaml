# The 1-D via-point task of issue 24: one DMP from 0 to 1 in 0.5 s passing 0.5 at 0.3 s, from zero
# weights (no demonstration), 10 roll-outs per update, 100 updates, the project's Eq. 9 costs.
# benchmarks/peers.py sweeps pi2.noise over {2, 20, 200} for fixed-sigma PI² and PI²-CMA.
seed: 0
init: zeros
robot: point_mass.xml
sim: {backend: kinematic}
dmp: {n_basis: 10, n_steps: 50, dt: 0.01}
task:
  joints: [x]
  start: [0.0]
  goal: [1.0]
  via: {point: [0.5], time: 0.3, space: joint}
pi2:
  n_rollouts: 10
  n_updates: 100
  noise: 20.0
  noise_units: weights        # σ in the weights' units (the reference's std)
  schedule: constant
  covariance: fixed
