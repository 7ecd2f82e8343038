# The Franka Emika Panda loaded from example-robot-data's URDF through the generic arm plant
# (drake_aic/plants/arm.py) instead of drake_aic/plants/panda.py: the same model (fingers welded
# closed, Franka's effort limits from the URDF, the 1000 N·m/s torque-rate limit, the SRDF's
# collision filters), so its runs equal the panda scenario's bit for bit
# (tests/test_arm_plant.py). Otherwise the panda scenario (drake_aic/scenarios/panda.yaml).
controller: aic
robot:
  plant: arm
  arm:
    model: package://example-robot-data/robots/panda_description/urdf/panda.urdf
    joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
    base: panda_link0
    srdf: package://example-robot-data/robots/panda_description/srdf/panda.srdf
    effort_limits: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]   # N·m, Franka's (the URDF's own values, stated)
    torque_rate_limit: 1000.0        # N·m/s, Franka's
    payload_frame: panda_link8       # the flange; the payload sits at the hand's TCP
    payload_offset: [0.0, 0.0, 0.1034]
    max_payload: 3.0
    goals:                           # the baseline's pick-and-place goals (drake_aic/runs/targets.py)
      center: [0.0345, -0.1678, -0.0003, -1.7453, 0.0091, 1.5659, 0.8246]
      right: [0.1509, 0.2359, -0.4589, -2.4479, 0.0600, 2.6241, 0.4504]
      release: [0.7426, 0.3365, -0.3944, -2.4355, 0.2647, 2.7464, 0.9016]
  payload_mass: 0.0         # kg, unknown to the gravity compensation
  initial_position: [0.0, -0.7853981633974483, 0.0, -2.356194490192345, 0.0, 1.5707963267948966, 0.7853981633974483]  # home
  initial_velocity: 0.0
task:
  kind: pick_and_place
  target: [0.0345, -0.1678, -0.0003, -1.7453, 0.0091, 1.5659, 0.8246]   # step task: Center
aic:
  initial_mu_pp: 0.0
  initial_action: 0.0
  kappa_mu: 11.67           # 1/s, the baseline's published value
  kappa_a: 200.0            # 1/s, the baseline's real-robot value
  sigma_o_inv: 1.5
  sigma_o_prime_inv: 0.5
  sigma_mu_inv: 0.1
  sigma_mu_prime_inv: 0.5
  tau_inv: 1.0
  log_det_terms: true
  action_limit: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]   # Nm, Franka's effort limits
learning:
  tau_inv_min: 0.5
  precision_min: 0.01
  precision_max: 100.0
  learn: []
  kappa_sigma: 0.0
  kappa_tau: 0.0
sensor:
  noise_std: 1.0e-4         # rad and rad/s
run:
  time_step: 0.001          # s: the robot's 1 kHz control loop
  duration: 30.0            # s
  close_loop: true
  seed: 0
