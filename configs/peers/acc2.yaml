# The 2010 PI² reference's `acc2` protocol (Theodorou, Buchli & Schaal; Schaal's runPI2Learning):
# two DMPs drive a 2-DOF point mass from (0, 0) to (1, 1) in T = 0.5 s with little acceleration
# and a short parameter vector; std 20, 10 roll-outs an update of which the 5 best of the last are
# re-used, 100 updates,
# noise annealed by max(0.1, (U - u)/U). Mapped onto tsjax in docs/reference-runs.md: the reference
# integrates 2T, so dmp.n_steps * dmp.dt = 1 s; its DMP variant is LWR, exponential phase
# (alpha_s = 25/3), no gate, alpha_x = 25; its start point is its minimum-jerk fit
# (reference_start.npz, written by tools/reference_start.py); its weights and std are tsjax's.
# Its formulation exactly: explicit-Euler DMP and Euler phase, the unit point mass on DMP
# acceleration plus PD (kp 1, kd 2), its cost windows, basis noise and slot re-use (the keys below).
seed: 0
init: reference_start.npz
robot: point_mass.xml
sim: {backend: point_mass, kp: 1.0, kd: 2.0}  # the reference's unit mass: DMP acceleration plus PD
dmp:
  forcing: lwr
  n_basis: 10
  n_steps: 100
  dt: 0.01
  alpha_x: 25.0
  phase: exponential
  alpha_s: 8.333333333333334
  gating: none
  integrator: explicit        # the reference's dcp.m: y from the old z
  phase_steps: euler          # its canonical system by Euler steps
task:
  joints: [x, y]
  start: [0.0, 0.0]
  goal: [1.0, 1.0]
  via: {point: [0.5, 0.2], time: 0.3, space: joint}
cost: {acc: 1000.0, force: 0.0, via: 0.0, terminal: 1000.0, control: 1.0,
       horizon: 0.5}          # acc and control for t <= T, the terminal term at every step after
pi2:
  n_rollouts: 10              # roll-outs an update, of which (from the second) the 5 kept ones
  n_reuse: 5
  reuse: slots                # take the first slots, re-scored with the current mean
  n_updates: 100
  noise: 20.0
  noise_units: weights        # σ in the weights' units (the reference's std)
  schedule: anneal_ahead      # noise x max(0.1, (U - i)/U) at update i = 1..U
  exploration: basis          # "basis noise": only the most active basis function's weight
  noise_until: 0.5            # and none after T
  temperature: 10.0
