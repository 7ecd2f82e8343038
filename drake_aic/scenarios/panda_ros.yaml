# The Panda of drake_aic/scenarios/panda.yaml with the per-joint sensory precisions of the
# baseline's ROS controller, which retunes its last joints "to have less jitter": Σ_o⁻¹ and
# Σ_o'⁻¹ of joints 5, 6, 7 × 0.1, 0.05, 0.01 (the franka_aic ROS package of Pezzato et al.,
# AIC_controller.cpp, starting(): "Re-tunin of last joints"), here over the
# paper's 1.5 and 0.5. The precision floor is lowered below joint 7's 0.005 so that learned
# runs start there. Otherwise the panda scenario.
controller: aic
robot:
  plant: panda
  payload_mass: 0.0         # kg, unknown to the gravity compensation
  initial_position: [0.0, -0.7853981633974483, 0.0, -2.356194490192345, 0.0, 1.5707963267948966, 0.7853981633974483]  # home
  initial_velocity: 0.0
task:
  kind: pick_and_place
  target: [0.0345, -0.1678, -0.0003, -1.7453, 0.0091, 1.5659, 0.8246]   # step task: Center
aic:
  kappa_mu: 11.67           # 1/s, the baseline's published value
  kappa_a: 200.0            # 1/s, the baseline's real-robot value
  sigma_o_inv: [1.5, 1.5, 1.5, 1.5, 0.15, 0.075, 0.015]
  sigma_o_prime_inv: [0.5, 0.5, 0.5, 0.5, 0.05, 0.025, 0.005]
  sigma_mu_inv: 0.1
  sigma_mu_prime_inv: 0.5
  tau_inv: 1.0
  log_det_terms: true
  action_limit: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]   # Nm, Franka's effort limits
  initial_mu_pp: 0.0
  initial_action: 0.0
learning:
  learn: []
  kappa_sigma: 0.0
  kappa_tau: 0.0
  tau_inv_min: 0.5
  precision_min: 0.001
  precision_max: 100.0
sensor:
  noise_std: 1.0e-4         # rad and rad/s
run:
  time_step: 0.001          # s: the robot's 1 kHz control loop
  duration: 30.0            # s
  close_loop: true
  seed: 0
