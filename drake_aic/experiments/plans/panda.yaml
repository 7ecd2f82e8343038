# The paper's Panda experiments (Baioumy et al., ICRA 2021, §VI) as data: the cases of
# Tables I–III and Fig. 6 (the paper source's numbering), the learning-rate grid, the baseline and the tuning searches,
# and what the last full `drake-aic reproduce panda` chose (learning rates, tuned scales),
# which `demo` and the benchmark use. Every scenario starts from the shipped
# drake_aic/scenarios/panda.yaml; the mappings below are typed Scenario fields (dotted: aic.kappa_mu).
scenario: panda

# MAE (rad) of the real robot in the paper's Tables I, II and III:
# each case's [no updates, updating τ⁻¹, Σ_o⁻¹, Σ_o'⁻¹].
table_I:
  field: aic.sigma_mu_inv        # × I
  cases: [0.1, 0.3, 0.5]
  paper: [[0.028, 0.028], [0.088, 0.025], [0.118, 0.032]]
table_II:
  field: aic.tau_inv             # × I, at the tuned Σ_μ⁻¹ = 0.1
  cases: [2.0, 3.0]
  paper: [[0.091, 0.025], [0.123, 0.032]]
table_III:
  field: robot.payload_mass        # kg
  cases: [1.0, 2.0, 3.0]
  paper: [[0.024, 0.020], [0.029, 0.020], [0.027, 0.021]]

# The paper's method: learn τ⁻¹, Σ_o⁻¹ and Σ_o'⁻¹.
updates: {learning.learn: [tau, sensory_precision]}
# Candidate learning rates (1/s), searched one coordinate at a time: κ_σ over its grid at
# κ_τ = kappa_tau_first, then κ_τ over its grid at the best κ_σ (6 pairs, not 12).
kappa_sigma_grid: [0.1, 1.0, 10.0]
kappa_tau_grid: [0.01, 0.1, 1.0, 10.0]
kappa_tau_first: 1.0

# The baseline AIC of Pezzato et al. (RA-L 2020), its published real-robot settings:
# cpezzato/active_inference, AICpandapickplace.cpp (var_mu = 5, var_muprime = 10,
# var_q = var_qdot = 1, k_mu = 11.67, k_a = 200); its loop updates the belief, then
# computes the action from the updated belief.
baseline:
  aic.tau_inv: 1.0
  aic.log_det_terms: false
  learning.learn: []
  aic.sigma_mu_inv: 0.2
  aic.sigma_mu_prime_inv: 0.1
  aic.sigma_o_inv: 1.0
  aic.sigma_o_prime_inv: 1.0
  aic.kappa_mu: 11.67
  aic.kappa_a: 200.0
  aic.action_belief: after_update
baseline_kappa_a_gazebo: 700.0   # the baseline's Gazebo κ_a: one extra run shows κ_a's effect

# Table III, "tuned to perform alike with no payload": each controller's free scale is
# searched in [lo, hi] until its no-payload MAE is within match_tolerance of the AIC's.
pd_zeta: 1.0                     # damping ratio of the PD rule
match_tolerance: 0.01            # |MAE / target − 1| at which a gain search stops
max_search_steps: 8              # evaluations after the two bracket ends
search:
  baseline: {lo: 2.0, hi: 11.67}   # κ_μ, below its published value
  pid: {lo: 0.1, hi: 1.0, nominal: 1.0}
  pd: {lo: 0.5, hi: 8.0}
  pid3: {lo: 0.5, hi: 8.0}
  idc: {lo: 0.5, hi: 4.0}      # Drake's InverseDynamicsController, kp = 3ω², ki = ω³, kd = 3ω (ω = 6 hits the effort limits)
  uaic: {lo: 0.02, hi: 0.5}    # the u-AIC's K_p, K_d, K_i × c (c ≥ 1 goes unstable on the wrist joints)
  mrac: {lo: 0.05, hi: 1.0}    # the MRAC's gains × c

# Fig. 6: the step from home to the goal that moves every joint (Center moves only
# joints 2 and 4 by more than 0.04 rad), at Σ_μ⁻¹ = 0.3 I.
fig7: {sigma_mu_inv: 0.3, goal: release, duration: 8.0}

# --quick: shortened runs that check the pipeline (not the results).
quick:
  duration: 0.5
  fig7_duration: 0.5
  kappa_sigma_grid: [1.0, 10.0]
  kappa_tau_grid: [0.01]
  max_search_steps: 1

# What the last full `drake-aic reproduce panda --out docs/results` chose (docs/results.md):
# the learning rates of every "with updates" run and of `demo`, and each controller's
# tuned scale (pid3: the full PID's ω, used by the benchmark).
chosen:
  kappa_sigma: 1.0
  kappa_tau: 0.01
tuned_scales:
  baseline: 4.6390622712614835
  pid: 1.0
  pd: 1.5493707411987505
  pid3: 1.286435960363536
  idc: 1.1402564834355948
  uaic: 0.05495905598839081
  mrac: 0.2678380031373498
