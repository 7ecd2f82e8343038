# The paper's protocol, tested (issue 18): how long each goal of the pick-and-place lasts
# and where the arm starts (the time base), controls that tell learning from a clock, seeds
# with 95 % intervals, learning rates chosen on some cases and scored on others, and the
# robot's reflected rotor inertia and the baseline's per-joint gains. The cases of
# Tables I–III come from plans/panda.yaml (not copied); every mapping of scenario changes
# below is typed, with dotted fields, over drake_aic/scenarios/panda.yaml.
scenario: panda

# Every run logs every 10th step (run.log_period): the MAE is the mean over those samples.
log_period: 0.01

# The time base: the baseline's five goals (Center, Right, Center, Release, Center), each
# held task.segment_length seconds, from home or from Center (task.start); run.duration =
# 5 × task.segment_length.
time_base:
  segment_length: [6.0, 10.0, 15.0, 20.0, 30.0]
  start: [home, center]
  tables: [I, II]            # Table III (payloads) is run on the two readings below only
# The baseline's published schedule (cpezzato/active_inference, AICpandapickplace.cpp).
baseline_reading: {segment_length: 6.0, start: home}

# Which reading fits the paper: the score is the mean over the Table I/II cells (each
# case without and with updates) of |ln(MAE / paper's MAE)|, MAE over μ and 7 joints (the
# paper's definition); a reading is "consistent" when every cell is within `factor` of the
# paper's value. The lowest score is the best-matching reading.
match: {metric: mae_mu, factor: 1.5}

# Robots and gains, on both readings, Tables I–III without and with updates.
robots:
  ideal: {}
  reflected_inertia: {robot.reflected_inertia: fr3}   # Franka's FR3 data, as Drake's own Franka model
  franka_like: {robot.effects: franka_like}     # filter, delay, residual friction and the inertia
  # The baseline's ROS controller retunes its last joints "to have less jitter": Σ_o⁻¹ and
  # Σ_o'⁻¹ of joints 5, 6, 7 × 0.1, 0.05, 0.01 (AIC_controller.cpp of Pezzato's franka_aic
  # ROS package, starting(): "Re-tunin of last joints"); here over the paper's 1.5 and 0.5.
  ros_gains:
    aic.sigma_o_inv: [1.5, 1.5, 1.5, 1.5, 0.15, 0.075, 0.015]
    aic.sigma_o_prime_inv: [0.5, 0.5, 0.5, 0.5, 0.05, 0.025, 0.005]
    learning.precision_min: [0.001]   # below joint 7's 0.005, so the learned runs may start there

# Controls for learning (Table I/II cases, both readings): (a) the gains fixed at the
# learned run's final Σ_o⁻¹, Σ_o'⁻¹, τ⁻¹; (b) the time ramp; (c) sensor noise (rad, rad/s),
# learning and the ramp at each level.
# 0.1 and 0.3 are our additions: at the issue's levels ⟨P ε²⟩ stays ≪ 1 over these runs (P ends
# near 5.7 on the 30 s schedule, so 1/⟨ε²⟩ binds only once ε nears 1/√5.7 ≈ 0.4 rad).
noise: [1.0e-4, 1.0e-3, 1.0e-2, 1.0e-1, 3.0e-1]
# A case counts as a clock when both controls are within this fraction of the learned MAE.
clock_tolerance: 0.02

# Seeds 0 … seeds−1 for every Table I–III cell (without and with updates) on both readings.
seeds: 10

# Held-out learning rates: every pair of the grid runs every Table I–III case (baseline
# reading); a pair is chosen by the lowest mean MAE (metric above) on `choose` and scored
# on `score`. κ_τ reaches past the old grid's edge 0.01.
rates:
  kappa_sigma: [0.1, 0.3, 1.0, 3.0]   # 0.1: below 0.3, which both splits chose at the edge of [0.3, 3]
  kappa_tau: [0.001, 0.003, 0.01, 0.1, 1.0]
  splits:
    - {choose: [I], score: [II, III]}
    - {choose: [II], score: [I, III]}

# Linearized at every goal (drake_aic/analysis/stability.py): ρ and the least-damped mode of
# these precisions (Σ_o⁻¹, Σ_o'⁻¹) on each robot, the tuned Σ_μ⁻¹ = 0.1.
stability:
  precisions: [[1.5, 0.5], [1.5, 3.0], [1.5, 4.0], [5.68, 5.5]]
  robots: [ideal, reflected_inertia, franka_like, franka_like_no_inertia]
  extra_robots:
    franka_like_no_inertia: {robot.effects: franka_like, robot.reflected_inertia: none}

# Profiles: smaller runs of the same study (the report lists what a profile cut from the
# axes above; docs/protocol.md states how long a start from nothing takes). `core` is
# the baseline's schedule with the controls and the reflected inertia (what fitted in one
# session), `reduced` adds the whole time base and the rest at fewer values, with 10 seeds a cell on
# the baseline's schedule; `best` holds what
# runs on the best-matching reading. --quick: shortened runs that check the pipeline.
profiles:
  core:
    readings: [[6.0, home]]
    tables: [I]
    robots: [ideal, reflected_inertia]
    seeds: 1
    seed_tables: [I]
    noise: [1.0e-4]
    rates_kappa_sigma: []
    rates_kappa_tau: []
    stability_robots: [ideal, reflected_inertia, franka_like, franka_like_no_inertia]
    stability_precisions: [[1.5, 0.5], [5.68, 5.5]]
    best: {robots: [ideal]}
    fixed_on_best: false
  reduced:
    readings: [[6.0, home], [6.0, center], [10.0, home], [10.0, center], [15.0, home], [15.0, center],
               [20.0, home], [20.0, center], [30.0, home], [30.0, center]]   # the whole time base
    robots: [ideal, reflected_inertia, franka_like]
    seeds: 10                   # every Table I–III cell on the baseline's schedule (1 on the best reading)
    seed_tables: [I, II, III]
    noise: [1.0e-4, 1.0e-2, 1.0e-1]
    rates_kappa_sigma: [1.0]
    rates_kappa_tau: [0.001, 0.01, 0.1]
    best: {robots: [ideal], seeds: 1, noise: [1.0e-4]}
    fixed_on_best: false
  quick:
    readings: [[0.1, home], [0.1, center]]
    tables: [I]
    robots: [ideal, reflected_inertia]
    seeds: 2
    seed_tables: [I]
    noise: [1.0e-4, 1.0e-1]
    rates_kappa_sigma: [1.0]
    rates_kappa_tau: [0.001, 0.01]
    stability_robots: [ideal, reflected_inertia]
    stability_precisions: [[1.5, 0.5]]
    best: {robots: [ideal], seeds: 1, noise: [1.0e-4]}
