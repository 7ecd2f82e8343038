# The robot-fidelity study (issue 12): the Panda cases of Tables I–III (taken from
# plans/panda.yaml, not copied) under each of the real robot's imperfections alone and
# under the franka_like preset (drake_aic/plants/franka_effects.py), in both readings of
# the tables, without updates and with the paper's updates at the rates the panda plan
# chose. Every mapping below is typed Scenario changes (dotted fields) over drake_aic/scenarios/panda.yaml.
scenario: panda

# Each imperfection alone (its value as in the franka_like preset where the preset has it),
# then the preset itself. Order = the report's row order.
robots:
  ideal: {}
  torque_filter: {robot.torque_filter_hz: 100.0}        # libfranka's default cutoff (Hz)
  command_delay: {robot.command_delay_steps: 1}         # one control step (1 ms)
  residual_friction: {robot.friction: residual, robot.friction_residual_fraction: 0.75}
  identified_friction: {robot.friction: identified}     # Gaz et al.'s whole model, no compensation
  gravity_error: {robot.gravity_model_error: 0.05}      # the compensation's link masses 5 % heavy (our choice)
  franka_like: {robot.effects: franka_like, robot.reflected_inertia: none}   # as run before the preset had it

# The two readings of the tables: the baseline's 30 s pick-and-place (the shipped
# scenario), and a single 6 s step from home to Center (the shipped step target).
readings:
  pick_and_place: {}
  step: {task.kind: step, run.duration: 6.0}

# The paper's Fig. 6 plots 6 joints and does not say which; we take joints 1–6 (0-based
# indices), leaving out joint 7, the flange's rotation.
shown_joints: [0, 1, 2, 3, 4, 5]

# Table III's tuned controllers (plans/panda.yaml tuned_scales, tuned on the ideal robot)
# are re-run on these robots in the pick-and-place reading, no re-tuning.
controllers: [baseline, pid, pd, pid3, idc]
controllers_on: [ideal, franka_like]

# The learning rate κ_σ re-chosen on this robot, by the panda plan's rule (lowest mean
# MAE over the five Table I/II cases, pick-and-place) over kappa_sigma_grid at the plan's
# chosen κ_τ; the re-chosen rate is then run on every case in both readings.
rechoose_on: franka_like
kappa_sigma_grid: [0.01, 0.03, 0.1, 0.3, 1.0]

# --quick: shortened runs on two robots that check the pipeline (not the results).
quick:
  duration: 0.3
  robots: [ideal, franka_like]
  kappa_sigma_grid: [0.1, 1.0]
  controllers: [pid3]
  stability: {sigma_o_inv: [1.5], sigma_o_prime_inv: [0.5, 4.0]}

# The loop linearized at every goal, learner frozen (drake_aic/analysis/stability.py), on
# these robots: the tuned AIC (Σ_μ⁻¹ = 0.1) over Σ_o⁻¹ × Σ_o'⁻¹ (the first values are the
# shipped tuning; 5.7 and 5.5 are about where 30 s of learning at κ_σ = 1 ends), and Table
# III's baseline at its tuned scale with no payload.
stability:
  robots: [ideal, franka_like]
  sigma_o_inv: [1.5, 5.7]
  sigma_o_prime_inv: [0.5, 1.0, 2.0, 3.0, 4.0, 5.5]
