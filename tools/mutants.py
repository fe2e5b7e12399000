"""Mutation check: would the tests notice a plausible one-line bug in the core? (issue 27)

    python tools/mutants.py                       # every mutant; exit 1 on a miss or an error
    python tools/mutants.py --list                # the table, nothing run
    python tools/mutants.py --only pi2-no-projection --only via-cost-one-step-late
    python tools/mutants.py --count               # run the named tests to the end: how many fail

Each mutant in MUTANTS is one line of the core replaced by a plausible bug, with the tests that
must catch it (pytest node ids: a file, or file::test). For each, the repository (this checkout,
without .git and caches) is copied to a temporary directory, the one line is edited there (the
original must occur exactly once, matched without its indentation, else that is an error), and
the named tests run there with ``PYTHONPATH=<copy> python -m pytest -x -q -p no:xdist``. A mutant
is *caught* when a test fails, *missed* when they all pass; a collection or usage error (a broken
mutant or node id) is an *error*. First the union of the named tests runs once on an unmutated
copy (skip with ``--no-baseline``): a test that fails there would catch every mutant falsely.

Not part of the default test run (it takes ~25 min on 2 CPU cores). Run it before resolving an
issue that touches the core; when a file moves, change its path in MUTANTS (data, at the top).
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
# The core's files (change a path here when a module moves).
PI2 = "twospace_jax/pi2.py"
STRATEGIES = "twospace_jax/strategies.py"
BASIS = "twospace_jax/basis.py"
DMP = "twospace_jax/dmp.py"
IMITATION = "twospace_jax/imitation.py"
GMM = "twospace_jax/gmm.py"
COST = "twospace_jax/cost.py"
PROBLEM = "twospace_jax/problem.py"
ROBOT = "twospace_jax/robot.py"
SIM = "twospace_jax/sim/mjx.py"
CONTACTS = "twospace_jax/contacts.py"
DYNAMICS = "twospace_jax/sim/dynamics.py"
TASK_CONTACTS = "tests/test_own_robot.py::test_contacts_default_to_those_the_task_can_make"
MARGIN_KEPT = "tests/test_contact_margin.py::test_a_geom_just_inside_the_margin_is_kept_and_one_just_outside_dropped"
MARGIN_SWUNG = "tests/test_contact_margin.py::test_a_geom_the_envelope_brings_within_the_margin_is_kept"
RANDOMIZE = "tests/test_randomize.py::"
# Tests named by several mutants.
HAND = "tests/test_oracles.py::test_one_pi2_update_worked_by_hand"
PI2_ORACLE = "tests/test_oracles.py::test_pi2_update_equals_the_loop_oracle"
PI2_REFERENCE = "tests/test_pi2.py::test_one_update_equals_numpy_reference"
KINEMATIC = "tests/test_pi2.py::test_kinematic_rollout_and_cost_equal_numpy_reference"
REUSE = "tests/test_oracles.py::test_rollout_reuse_equals_the_loop_oracle"
REUSE_TOY = "tests/test_pi2.py::test_reuse_keeps_the_best_rollouts_relative_to_the_new_mean"
CMA = "tests/test_oracles.py::test_bounded_pi2_cma_covariance_equals_the_loop_oracle"
GRID = "tests/test_dmp.py::test_time_grid_phase_and_gate_equal_their_closed_forms"
EULER = "tests/test_dmp.py::test_first_steps_are_semi_implicit_euler_from_rest"
LINEAR_FIT = "tests/test_dmp.py::test_a_forcing_the_basis_can_represent_is_fit_exactly"
COST_REFERENCE = "tests/test_cost.py::test_joint_space_step_costs_equal_numpy_reference"
MJX_C = "tests/test_mjx.py::test_mjx_matches_mujoco_c"
TWOSPACE = "twospace_jax/twospace.py"
# Issue 34's oracles and distribution tests (drawn inputs: hypothesis).
REFIT = "tests/test_refit_oracle.py::"
E_STEP = REFIT + "test_e_step_equals_the_oracle"
M_STEP = REFIT + "test_m_step_with_its_floor_equals_the_oracle"
WHOLE_FIT = REFIT + "test_a_whole_fit_equals_the_oracle_em"
SEEDING = REFIT + "test_kmeans_plus_plus_equals_the_greedy_oracle"
SEEDING_CHI2 = REFIT + "test_kmeans_plus_plus_draws_pass_a_chi_square_test_of_w_d_squared"
ELITES = REFIT + "test_elite_points_and_weights_equal_the_oracle"
PROPOSE = REFIT + "test_a_proposed_refit_is_the_oracles_pipeline"
PROJECTION = REFIT + "test_function_refit_is_the_ridge_projection_of_the_profile"
DRAWN = "tests/test_distributions.py::"
QUANTILES = DRAWN + "test_each_factor_is_its_quantile_function_of_its_own_uniform"
KS = DRAWN + "test_a_log_uniform_factor_is_log_uniform_and_a_uniform_one_uniform"
DELAYS = DRAWN + "test_a_delay_is_uniform_over_its_whole_steps_both_ends_included"
ADAPTED_NOISE = DRAWN + "test_adapted_exploration_noise_has_the_adapted_covariance"
SCALED_NOISE = DRAWN + "test_trajectory_units_noise_has_variance_sigma_squared_scale_squared"
SIGMA_NOISE = DRAWN + "test_a_search_samples_its_sigma_not_its_variance"


class Mutant(NamedTuple):
    name: str
    path: str  # relative to the repository
    original: str  # the whole line, without its indentation
    mutated: str  # what replaces it (the indentation is kept)
    tests: tuple[str, ...]  # pytest node ids that must catch it


MUTANTS = (
    # --- the five bugs of issue 27's table
    Mutant("pi2-no-time-weighting", PI2,
           "weight = (n_steps - jnp.arange(n_steps))[:, None, None] * jnp.abs(features)",
           "weight = jnp.abs(features)", (HAND, PI2_ORACLE, PI2_REFERENCE)),
    Mutant("pi2-no-projection", PI2,
           'dw_t = jnp.einsum("rn,rndm->ndm", p, (project_steps if steps else project)(features, all_eps))  # Eq. 7',
           'dw_t = jnp.einsum("rn,rndm->ndm" if steps else "rn,rdm->ndm", p, all_eps)',
           (HAND, PI2_ORACLE, PI2_REFERENCE)),
    Mutant("dmp-grid-one-step-late", DMP,
           "return jnp.arange(spec.n_steps) * spec.dt",
           "return (jnp.arange(spec.n_steps) + 1) * spec.dt", (GRID, KINEMATIC)),
    Mutant("via-cost-one-step-late", PROBLEM,
           "via_steps = [int(np.clip(round(v.time / cfg.dmp.dt) - 1, 0, n_steps - 1)) for v in task.vias]",
           "via_steps = [int(np.clip(round(v.time / cfg.dmp.dt), 0, n_steps - 1)) for v in task.vias]",
           ("tests/test_cost.py::test_a_via_time_charges_the_state_at_that_time", KINEMATIC)),
    Mutant("pibb-ranking-without-terminal-step", PI2,
           "p_episode, _ = probabilities(jnp.sum(all_costs, axis=-1), temperature, all_valid)",
           "p_episode, _ = probabilities(jnp.sum(all_costs[:, :-1], axis=-1), temperature, all_valid)",
           ("tests/test_oracles.py::test_pibb_update_equals_the_loop_oracle",
            "tests/test_oracles.py::test_pibb_ranks_by_the_terminal_step_too")),
    # --- more of the search methods
    Mutant("strategy-fitness-without-terminal-step", STRATEGIES,
           "fitness = jnp.where(valid, jnp.sum(step_costs, axis=-1), jnp.inf)",
           "fitness = jnp.where(valid, jnp.sum(step_costs[:, :-1], axis=-1), jnp.inf)",
           ("tests/test_oracles.py::test_a_strategy_ranks_by_every_cost_term",)),
    Mutant("pi2-cost-to-go-forwards", PI2,
           "return jnp.flip(jnp.cumsum(jnp.flip(step_costs, -1), -1), -1)",
           "return jnp.cumsum(step_costs, -1)", (HAND, PI2_ORACLE)),
    Mutant("pi2-costs-not-normalised", PI2,
           "normalised = jnp.where(usable, (costs - low) / safe_span, 0.0)",
           "normalised = jnp.where(usable, costs - low, 0.0)", (PI2_ORACLE, PI2_REFERENCE)),
    Mutant("pi2-temperature-sign", PI2,
           "logits = jnp.where(usable, -temperature * normalised, -jnp.inf)",
           "logits = jnp.where(usable, temperature * normalised, -jnp.inf)", (HAND, PI2_ORACLE)),
    Mutant("pi2-projection-without-guard", PI2,
           "norm = jnp.sum(features * features, axis=-1) + 1e-10  # [N, D]",
           "norm = jnp.sum(features * features, axis=-1)", (PI2_REFERENCE,)),
    Mutant("reuse-absolute-not-relative", PI2,
           "all_eps = jnp.concatenate([eps, state.reuse_params - state.mean], axis=0)",
           "all_eps = jnp.concatenate([eps, state.reuse_params], axis=0)", (REUSE, REUSE_TOY)),
    Mutant("reuse-keeps-the-worst", PI2,
           "order = jnp.argsort(totals)[:n_keep]",
           "order = jnp.argsort(-totals)[:n_keep]", (REUSE, REUSE_TOY)),
    Mutant("cma-floor-not-squared", PI2,
           "low = jnp.maximum(params.noise_min, params.cov_lower * params.noise) ** 2 * scale**2",
           "low = jnp.maximum(params.noise_min, params.cov_lower * params.noise) * scale**2", (CMA,)),
    Mutant("cma-unweighted", PI2,
           'adapted = jnp.einsum("r,rdm,rdk->dmk", weights, all_eps, all_eps)',
           'adapted = jnp.einsum("rdm,rdk->dmk", all_eps, all_eps) / all_eps.shape[0]', (CMA,)),
    Mutant("cma-probabilities-of-the-last-step", PI2,
           "return time_average(dw_t, features), p, p[:, 0]  # Eq. 8",
           "return time_average(dw_t, features), p, p[:, -1]", (CMA,)),
    # --- the basis, the DMP and imitation
    Mutant("basis-gaussian-without-half", BASIS,
           "logits = basis.log_priors - 0.5 * ((s - basis.centres) / basis.widths) ** 2",
           "logits = basis.log_priors - ((s - basis.centres) / basis.widths) ** 2",
           (PI2_REFERENCE, "tests/test_gmm.py::test_to_basis_equals_gmr")),
    Mutant("dmp-gate-sign", DMP,
           "return jax.nn.sigmoid(-spec.alpha_h * (t - spec.duration) / spec.duration)",
           "return jax.nn.sigmoid(spec.alpha_h * (t - spec.duration) / spec.duration)", (GRID, KINEMATIC)),
    Mutant("dmp-exponential-phase-without-tau", DMP,
           "return jnp.exp(-spec.alpha_s * t / spec.duration)",
           "return jnp.exp(-spec.alpha_s * t)", (GRID,)),
    Mutant("dmp-explicit-euler", DMP,
           'x = x + h / tau * (v_old if spec.integrator == "explicit" else v)',
           "x = x + h / tau * v_old", (EULER, KINEMATIC)),
    Mutant("dmp-acceleration-without-tau", DMP,
           "xdd = (v - v_before) / (tau * spec.dt)",
           "xdd = (v - v_before) / spec.dt", (EULER, KINEMATIC)),
    Mutant("dmp-amplitude-zero-at-equal-start-and-goal", DMP,
           "return jnp.where(span == 0.0, 1.0, span)",
           "return span", ("tests/test_dmp.py::test_equal_start_and_goal_keeps_the_forcing_term",)),
    Mutant("imitation-velocity-term-sign", IMITATION,
           "a_f = tau**2 * xdd - spec.alpha_x * (beta_x * (goal - demo) - tau * xd)",
           "a_f = tau**2 * xdd - spec.alpha_x * (beta_x * (goal - demo) + tau * xd)",
           ("tests/test_dmp.py::test_target_forcing_of_a_parabola",
            "tests/test_dmp.py::test_imitation_reproduces_the_demonstration_it_was_fit_to")),
    Mutant("imitation-without-amplitude", IMITATION,
           "y = forcing_term / (jnp.where(usable, h, 1.0)[:, None] * dmp_lib.amplitude(start, goal, spec.amplitude_floor))",
           "y = forcing_term / jnp.where(usable, h, 1.0)[:, None]", (LINEAR_FIT,)),
    Mutant("imitation-ilwr-slope-sign", IMITATION,
           "slopes = (c * p - b * q) / det",
           "slopes = (c * p + b * q) / det", (LINEAR_FIT,)),
    Mutant("imitation-lwr-denominator", IMITATION,
           "lwr = lambda: jnp.sum(gamma * s * y, axis=0) / (jnp.sum(gamma * s**2, axis=0) + ridge)  # noqa: E731",
           "lwr = lambda: jnp.sum(gamma * s * y, axis=0) / (jnp.sum(gamma * s, axis=0) + ridge)  # noqa: E731",
           (LINEAR_FIT,)),
    # --- the cost
    Mutant("cost-acceleration-without-half", COST,
           "acc = 0.5 * w.acc * jnp.sum(motion.qdd**2, axis=-1)",
           "acc = w.acc * jnp.sum(motion.qdd**2, axis=-1)", (COST_REFERENCE, KINEMATIC)),
    Mutant("cost-terminal-velocity-a-step-early", COST,
           "last = w.terminal * (jnp.sum(motion.qd[-1] ** 2) + jnp.sum((motion.q[-1] - targets.goal) ** 2))",
           "last = w.terminal * (jnp.sum(motion.qd[-2] ** 2) + jnp.sum((motion.q[-1] - targets.goal) ** 2))",
           (COST_REFERENCE, KINEMATIC)),
    # --- the mixture refit
    Mutant("gmm-means-not-normalised", GMM,
           "means = jnp.matmul(r_norm.T, x, precision=_EXACT)  # [C, d]",
           "means = jnp.matmul(r.T, x, precision=_EXACT)", ("tests/test_gmm.py::test_fit_recovers_known_mixture",)),
    Mutant("gmr-offset-sign", GMM,
           "return mu_s, var_s, slopes, mu_f - slopes * mu_s",
           "return mu_s, var_s, slopes, mu_f + slopes * mu_s", ("tests/test_gmm.py::test_gmr_recovers_a_line",)),
    Mutant("gmm-basis-width-is-the-variance", GMM,
           "widths = jnp.maximum(jnp.asarray(width_min, mu_s.dtype), jnp.sqrt(var_s))",
           "widths = jnp.maximum(jnp.asarray(width_min, mu_s.dtype), var_s)",
           ("tests/test_gmm.py::test_to_basis_equals_gmr",)),
    # --- the robot and the simulator
    Mutant("robot-pd-control-damps-position", ROBOT,
           "return kp * q_ref + kd * qd_ref",
           "return kp * q_ref + kd * q_ref",
           ("tests/test_robot.py::test_pd_actuator_force_is_the_pd_law", MJX_C)),
    Mutant("robot-damping-bias-sign", ROBOT,
           "model.actuator_biasprm[:, 2] = -kd_arr",
           "model.actuator_biasprm[:, 2] = kd_arr",
           ("tests/test_robot.py::test_pd_actuator_force_is_the_pd_law", MJX_C)),
    Mutant("sim-hold-a-substep-ahead", SIM,
           "frac = jnp.arange(n_substeps, dtype=q_ref.dtype) / n_substeps",
           "frac = (jnp.arange(n_substeps, dtype=q_ref.dtype) + 1) / n_substeps",
           (MJX_C, "tests/test_mjx.py::test_controls_hold_modes")),
    Mutant("sim-damping-gain-sign", SIM,
           "bias = bias.at[:, 1].set(-kp).at[:, 2].set(-kd)",
           "bias = bias.at[:, 1].set(-kp).at[:, 2].set(kd)", (MJX_C,)),
    Mutant("sim-acceleration-not-from-rest", SIM,
           "qd_prev = jnp.concatenate([jnp.zeros_like(qd[:1]), qd[:-1]], axis=0)",
           "qd_prev = jnp.concatenate([qd[:1], qd[:-1]], axis=0)", (MJX_C,)),
    # --- the contacts a user's task can make (issue 22)
    Mutant("contacts-envelope-ends-only", CONTACTS,
           "samples = rng.uniform(lo, hi, (N_SAMPLES, model.nq))",
           "samples = np.stack([lo, hi] * (N_SAMPLES // 2))", (TASK_CONTACTS,)),
    Mutant("contacts-meshes-kept", CONTACTS,
           "if int(g.type) == int(mujoco.mjtGeom.mjGEOM_MESH):",
           "if False:", (TASK_CONTACTS,)),
    Mutant("contacts-touched-ignores-penetration", CONTACTS,
           "lost = near(everything, rows, 0.0) - near(simulated, rows, 0.0)",
           "lost = near(simulated, rows, 0.0) - near(simulated, rows, 0.0)",
           ("tests/test_own_robot.py::test_a_movement_into_dropped_contacts_is_found",)),
    # --- mesh arms: the robot's base, a pair's price, capped hulls (issue 37)
    Mutant("contacts-base-is-environment", CONTACTS,
           "base.add(p.name)",
           "pass", ("tests/test_mesh_arms.py::test_the_fixed_base_is_the_robots_and_a_table_beside_it_the_environments",)),
    Mutant("mesh-pair-priced-by-its-smaller-hull", SIM,
           "return _interpolated(MESH_PAIR_US[kind], math.prod(meshes) ** (1 / len(meshes)))",
           "return _interpolated(MESH_PAIR_US[kind], min(meshes))",
           ("tests/test_mesh_arms.py::test_a_mesh_pair_is_priced_at_the_geometric_mean_of_its_hulls",)),
    Mutant("hulls-capped-for-point-clouds-too", ROBOT,
           "and (m.file or len(m.userface)) and m.inertia != mujoco.mjtMeshInertia.mjMESH_INERTIA_CONVEX]",
           "]", ("tests/test_mesh_arms.py::test_a_penetration_beyond_the_capped_hull_is_found_on_the_full_mesh",)),
    # --- randomised dynamics
    Mutant("delay-one-step-short", DYNAMICS,
           "start = delay_max - jnp.clip(dynamics.delay[0], 0, delay_max).astype(jnp.int32)",
           "start = delay_max - jnp.clip(dynamics.delay[0] - 1, 0, delay_max).astype(jnp.int32)",
           (RANDOMIZE + "test_a_drawn_delay_is_mujocos_actuator_delay",)),
    Mutant("state-noise-sign-flipped", DYNAMICS,
           "u = u - gain * std[0] * jax.random.normal(key, u.shape, u.dtype)",
           "u = u + gain * std[0] * jax.random.normal(key, u.shape, u.dtype)",
           (RANDOMIZE + "test_noise_on_the_state_the_pd_law_sees_is_mujoco_c_with_that_state",)),
    Mutant("diverged-shared-models-counted", DYNAMICS,
           "return jnp.any(jnp.isfinite(jnp.sum(components, axis=(2, 3))), axis=0)",
           "return jnp.all(jnp.isfinite(jnp.sum(components, axis=(2, 3))), axis=0)",
           (RANDOMIZE + "test_a_shared_model_every_roll_out_diverges_on_is_left_out",)),
    # --- issue 34: the refit piece by piece, the draws' distributions (drawn, non-unit inputs)
    Mutant("gmm-m-step-without-floor", GMM,
           "cov = 0.5 * (cov + jnp.swapaxes(cov, -1, -2)) + cov_floor * eye",
           "cov = 0.5 * (cov + jnp.swapaxes(cov, -1, -2))", (M_STEP, WHOLE_FIT)),
    Mutant("gmm-m-step-floor-twice", GMM,
           "cov = 0.5 * (cov + jnp.swapaxes(cov, -1, -2)) + cov_floor * eye",
           "cov = 0.5 * (cov + jnp.swapaxes(cov, -1, -2)) + 2 * cov_floor * eye", (M_STEP, WHOLE_FIT)),
    Mutant("gmm-m-step-ignores-point-weights", GMM,
           "r = resp * w[:, None]  # [P, C]",
           "r = resp / resp.shape[0]", (M_STEP, WHOLE_FIT)),
    Mutant("gmm-2d-covariance-not-normalised", GMM,
           "rt = r_norm.T",
           "rt = r.T", (M_STEP, WHOLE_FIT)),
    Mutant("gmm-e-step-without-proportions", GMM,
           "log_joint = _component_log_prob(gmm, x) + _log_proportions(gmm.weights)",
           "log_joint = _component_log_prob(gmm, x)", (E_STEP, WHOLE_FIT)),
    Mutant("gmm-2d-density-cross-term-sign", GMM,
           "maha = (c * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det",
           "maha = (c * dx * dx + 2.0 * b * dx * dy + a * dy * dy) / det", (E_STEP, WHOLE_FIT)),
    Mutant("gmm-log-det-not-doubled", GMM,
           "log_det = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)  # [C]",
           "log_det = jnp.sum(jnp.log(jnp.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)", (E_STEP, WHOLE_FIT)),
    Mutant("kmeans-draws-by-distance-not-squared", GMM,
           "p = w * (d2 / jnp.maximum(d2_max, jnp.finfo(x.dtype).tiny))",
           "p = w * jnp.sqrt(d2 / jnp.maximum(d2_max, jnp.finfo(x.dtype).tiny))", (SEEDING, SEEDING_CHI2)),
    Mutant("kmeans-draws-ignore-point-weights", GMM,
           "p = w * (d2 / jnp.maximum(d2_max, jnp.finfo(x.dtype).tiny))",
           "p = jnp.where(w > 0, d2 / jnp.maximum(d2_max, jnp.finfo(x.dtype).tiny), 0.0)", (SEEDING, SEEDING_CHI2)),
    Mutant("kmeans-keeps-the-worst-trial", GMM,
           "best = jnp.argmin(potential)",
           "best = jnp.argmax(potential)", (SEEDING, WHOLE_FIT)),
    Mutant("kmeans-potential-unweighted", GMM,
           "potential = jnp.matmul(d2_trials, w, precision=_EXACT)",
           "potential = jnp.sum(d2_trials, axis=-1)", (SEEDING, WHOLE_FIT)),
    Mutant("gmm-init-at-the-farthest-seed", GMM,
           "resp = jax.nn.one_hot(jnp.argmin(d2, axis=-1), n_components, dtype=x.dtype)",
           "resp = jax.nn.one_hot(jnp.argmax(d2, axis=-1), n_components, dtype=x.dtype)",
           (WHOLE_FIT, PROPOSE)),
    Mutant("elite-weights-at-temperature-one", TWOSPACE,
           "p, _ = pi2_lib.probabilities(elites.costs, temperature, jnp.isfinite(elites.costs))",
           "p, _ = pi2_lib.probabilities(elites.costs, 1.0, jnp.isfinite(elites.costs))", (ELITES, PROPOSE)),
    Mutant("refit-ridge-not-relative", TWOSPACE,
           "scale = jnp.sqrt(ridge * mean_diagonal)[:, None, None]",
           "scale = jnp.sqrt(ridge)", (PROJECTION, PROPOSE)),
    Mutant("amplitude-zero-floor-gives-zero", DMP,
           "magnitude = jnp.where(magnitude == 0.0, 1.0, magnitude)",
           "magnitude = magnitude",
           ("tests/test_exploration.py::test_floored_amplitude_equals_its_formula_for_every_floor",
            "tests/test_exploration.py::test_an_unbounded_joint_gets_a_zero_floor_and_a_bounded_one_a_tenth_of_its_range")),
    Mutant("amplitude-negative-at-equal-start-and-goal", DMP,
           "return jnp.where(span < 0.0, -magnitude, magnitude)",
           "return jnp.where(span <= 0.0, -magnitude, magnitude)",
           ("tests/test_exploration.py::test_floored_amplitude_equals_its_formula_for_every_floor",
            "tests/test_exploration.py::test_an_unbounded_joint_gets_a_zero_floor_and_a_bounded_one_a_tenth_of_its_range")),
    Mutant("contacts-reach-without-margin", CONTACTS,
           "reached = {p for p in near(model, samples, MARGIN) if ours(p[0]) != ours(p[1])}",
           "reached = {p for p in near(model, samples, 0.0) if ours(p[0]) != ours(p[1])}",
           (MARGIN_KEPT, MARGIN_SWUNG, TASK_CONTACTS)),
    Mutant("contacts-rest-without-margin", CONTACTS,
           "rest = {p for p in near(model, model.qpos0[None], MARGIN) if not (ours(p[0]) or ours(p[1]))}",
           "rest = {p for p in near(model, model.qpos0[None], 0.0) if not (ours(p[0]) or ours(p[1]))}",
           (MARGIN_KEPT, TASK_CONTACTS)),
    Mutant("contacts-margin-not-raised", CONTACTS,
           "model.geom_margin[:] = np.maximum(model.geom_margin, margin)",
           "model.geom_margin[:] = model.geom_margin",
           (MARGIN_KEPT, MARGIN_SWUNG, TASK_CONTACTS)),
    Mutant("delay-never-its-top", DYNAMICS,
           "return jnp.minimum(jnp.floor(lo + u * (hi - lo + 1)), hi)",
           "return jnp.floor(lo + u * (hi - lo))", (DELAYS, QUANTILES)),
    Mutant("delay-rounded", DYNAMICS,
           "return jnp.minimum(jnp.floor(lo + u * (hi - lo + 1)), hi)",
           "return jnp.round(lo + u * (hi - lo))", (DELAYS, QUANTILES)),
    Mutant("log-uniform-drawn-uniform", DYNAMICS,
           "return jnp.where(ranges.log[q], jnp.exp(log_lo + u * (log_hi - log_lo)), lo + u * (hi - lo))",
           "return lo + u * (hi - lo)", (KS, QUANTILES)),
    Mutant("log-uniform-skewed", DYNAMICS,
           "return jnp.where(ranges.log[q], jnp.exp(log_lo + u * (log_hi - log_lo)), lo + u * (hi - lo))",
           "return jnp.where(ranges.log[q], jnp.exp(log_lo + u * u * (log_hi - log_lo)), lo + u * (hi - lo))",
           (KS, QUANTILES)),
    Mutant("uniform-factor-from-zero", DYNAMICS,
           "return jnp.where(ranges.log[q], jnp.exp(log_lo + u * (log_hi - log_lo)), lo + u * (hi - lo))",
           "return jnp.where(ranges.log[q], jnp.exp(log_lo + u * (log_hi - log_lo)), lo + u * hi)", (KS, QUANTILES)),
    Mutant("noise-root-is-the-covariance", PI2,
           'root = jnp.einsum("dmk,dk,dnk->dmn", vectors, jnp.sqrt(jnp.clip(values, 0.0)), vectors)',
           'root = jnp.einsum("dmk,dk,dnk->dmn", vectors, jnp.clip(values, 0.0), vectors)',
           (ADAPTED_NOISE, SCALED_NOISE)),
    Mutant("isotropic-noise-is-the-variance", PI2,
           "return jnp.sqrt(jnp.diagonal(state.cov, axis1=-2, axis2=-1)) * z",
           "return jnp.diagonal(state.cov, axis1=-2, axis2=-1) * z", (SCALED_NOISE, SIGMA_NOISE)),
    Mutant("noise-shared-by-the-rollouts", PI2,
           "draw = lambda r: jax.random.normal(jax.random.fold_in(key, r), (n_dofs, n_weights), state.mean.dtype)  # noqa: E731",
           "draw = lambda r: jax.random.normal(key, (n_dofs, n_weights), state.mean.dtype)  # noqa: E731",
           (SCALED_NOISE, SIGMA_NOISE)),
)

_IGNORED = shutil.ignore_patterns(".git", ".venv", "__pycache__", ".pytest_cache", "*.egg-info", "runs", "build",
                                  "wheels", ".gl", "bench_out", "golden")


class MutantError(Exception):
    """The mutant cannot be applied (its line is missing or not unique)."""


def _hits(mutant: Mutant, lines) -> list[int]:
    return [i for i, line in enumerate(lines) if line.strip() == mutant.original]


def apply(mutant: Mutant, root: Path) -> None:
    """Replace the mutant's line in ``root``'s copy of its file (indentation kept)."""
    path = root / mutant.path
    if not path.is_file():
        raise MutantError(f"{mutant.name}: {mutant.path} does not exist")
    lines = path.read_text().splitlines(keepends=True)
    hits = _hits(mutant, lines)
    if len(hits) != 1:
        raise MutantError(f"{mutant.name}: the original line occurs {len(hits)} times in {mutant.path} "
                          f"(expected once): {mutant.original!r}")
    i = hits[0]
    indent = lines[i][: len(lines[i]) - len(lines[i].lstrip())]
    lines[i] = indent + mutant.mutated + "\n"
    path.write_text("".join(lines))


def run_tests(root: Path, tests, stop: bool) -> tuple[int, str]:
    """pytest on ``tests`` inside ``root`` with ``root`` first on the path: (exit code, output)."""
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:xdist", "-p", "no:cacheprovider",
               "-o", "addopts=", *(["-x"] if stop else []), *tests]
    env = {**os.environ, "PYTHONPATH": str(root), "PYTHONDONTWRITEBYTECODE": "1"}
    done = subprocess.run(command, cwd=root, env=env, capture_output=True, text=True)
    return done.returncode, done.stdout + done.stderr


def counts(output: str) -> tuple[int, int]:
    """(failed, run) from pytest's summary line."""
    found = {word: int(n) for n, word in re.findall(r"(\d+) (failed|passed|error)", output)}
    failed = found.get("failed", 0) + found.get("error", 0)
    return failed, failed + found.get("passed", 0)


def verdict(code: int) -> str:
    """pytest's exit code as a mutant's fate: 1 (a test failed) caught, 0 missed, else an error."""
    return {0: "MISSED", 1: "caught"}.get(code, "ERROR")


def check(mutant: Mutant, stop: bool) -> tuple[str, tuple[int, int], float, str]:
    """(verdict, (tests failed, run), seconds, output) of one mutant on a fresh copy of the repository."""
    with tempfile.TemporaryDirectory(prefix=f"mutant-{mutant.name}-") as tmp:
        root = Path(tmp) / "repo"
        shutil.copytree(ROOT, root, ignore=_IGNORED)
        try:
            apply(mutant, root)
        except MutantError as err:
            return "ERROR", (0, 0), 0.0, str(err)
        start = time.perf_counter()
        code, output = run_tests(root, mutant.tests, stop)
        return verdict(code), counts(output), time.perf_counter() - start, output


def baseline(mutants) -> bool:
    """Do all the named tests pass on an unmutated copy? (Prints the failures if not.)"""
    tests = sorted({t for m in mutants for t in m.tests})
    with tempfile.TemporaryDirectory(prefix="mutant-baseline-") as tmp:
        root = Path(tmp) / "repo"
        shutil.copytree(ROOT, root, ignore=_IGNORED)
        start = time.perf_counter()
        code, output = run_tests(root, tests, stop=False)
    print(f"baseline: {len(tests)} tests on the unmutated code: {'pass' if code == 0 else 'FAIL'} "
          f"({time.perf_counter() - start:.0f} s)", flush=True)
    if code != 0:
        print(output[-4000:], file=sys.stderr)
    return code == 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--list", action="store_true", help="print the mutants and their tests, run nothing")
    parser.add_argument("--only", action="append", default=[], metavar="NAME", help="run this mutant (repeatable)")
    parser.add_argument("--count", action="store_true",
                        help="run every named test (no -x) and report how many fail")
    parser.add_argument("--no-baseline", action="store_true", help="skip the run on the unmutated code")
    args = parser.parse_args(argv)
    names = {m.name for m in MUTANTS}
    unknown = sorted(set(args.only) - names)
    if unknown:
        print(f"error: unknown mutant {unknown[0]!r}; --list shows them", file=sys.stderr)
        return 2
    mutants = [m for m in MUTANTS if not args.only or m.name in args.only]
    if args.list:  # exit 1 if a mutant's original line is gone or ambiguous: it no longer checks anything
        stale = 0
        for m in mutants:
            path = ROOT / m.path
            found = len(_hits(m, path.read_text().splitlines())) if path.is_file() else 0
            note = "" if found == 1 else f"  ERROR: the original line occurs {found} times"
            stale += found != 1
            print(f"{m.name} ({m.path}){note}\n    - {m.original}\n    + {m.mutated}\n    tests: {', '.join(m.tests)}")
        return 1 if stale else 0
    if not args.no_baseline and not baseline(mutants):
        print("error: the named tests fail without a mutation", file=sys.stderr)
        return 1
    rows = []
    for m in mutants:
        fate, (failed, run), seconds, output = check(m, stop=not args.count)
        rows.append((m.name, m.path.removeprefix("twospace_jax/"), fate, failed, run, seconds))
        print(f"{fate:7s} {m.name} ({seconds:.0f} s)", flush=True)
        if fate == "ERROR":
            print(output[-3000:], file=sys.stderr)
    stopped = "" if args.count else " (-x)"
    print(f"\n| mutant | file | result | tests failed / run{stopped} | s |\n|---|---|---|---|---|")
    for name, path, fate, failed, run, seconds in rows:
        print(f"| {name} | {path} | {fate} | {failed} / {run} | {seconds:.0f} |")
    bad = [r for r in rows if r[2] != "caught"]
    print(f"\n{len(rows)} mutants: {len(rows) - len(bad)} caught, "
          f"{sum(r[2] == 'MISSED' for r in rows)} missed, {sum(r[2] == 'ERROR' for r in rows)} errors")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
