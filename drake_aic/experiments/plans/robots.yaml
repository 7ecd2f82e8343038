# The per-robot study (drake-aic reproduce robots --out docs/robots): every shipped arm under
# the AIC without and with learning, the u-AIC, the MRAC, Drake's PidController and its InverseDynamicsController,
# on a step and a two-goal schedule. Every scenario starts from the arm's shipped
# drake_aic/scenarios/<arm>.yaml (the AIC at the Panda's gains); the mappings are typed changes (dotted fields).

# The arms, by shipped scenario name; panda_urdf is the Panda through the same generic path.
# Each names its step goal and the two goals of its schedule (from its arm.goals).
arms:
  panda_urdf: {step: release, schedule: [center, release]}   # release moves every joint (Fig. 6's step)
  twodofs: {step: a, schedule: [a, b]}
  ur10: {step: a, schedule: [a, b]}
  kinova: {step: a, schedule: [a, b]}
  z1: {step: a, schedule: [a, b]}
  xarm7: {step: a, schedule: [a, b]}

step_duration: 5.0        # s, from the arm's home to its step goal
schedule_duration: 8.0    # s, half at each goal of the schedule

# The common target of every search, on the step: the MAE equal to this fraction of the
# step's mean initial error |μ_d − q(0)|. On a 5 s step the AIC at the Panda's gains reaches
# about 0.29 on every arm whose κ_a is ample (its belief, not its action gain, sets that
# pace: docs/robots.md), so 0.32 is a pace every controller can match on every arm.
target_ratio: 0.32
match_tolerance: 0.05     # |MAE / target − 1| at which a search stops
max_search_steps: 3       # evaluations after the two bracket ends

# Each controller's one free scale and its search range [lo, hi] (log scale).
search:
  aic: {lo: 0.001, hi: 10.0}       # c: κ_a = c × the Panda's κ_a, everything else the Panda's
  aic_learn: {lo: 0.001, hi: 10.0} # the same c, learning τ⁻¹, Σ_o⁻¹, Σ_o'⁻¹ at reproduce panda's rates
  uaic: {lo: 0.001, hi: 10.0}      # c: the u-AIC's K_p, K_d, K_i × c (its published franka_dev gains at c = 1)
  mrac: {lo: 0.01, hi: 10.0}       # c: the MRAC's α1, α2 and adaptation gains × c (published at c = 1)
  pid: {lo: 0.25, hi: 16.0}        # ω (rad/s): kp = 3 M_jj ω², ki = M_jj ω³, kd = 3 M_jj ω
  idc: {lo: 0.25, hi: 16.0}        # ω (rad/s): kp = 3 ω², ki = ω³, kd = 3 ω (computed torque)

# The Panda's gains "transfer" to an arm if, unchanged, they run its step and schedule to the
# end, stable at every goal (spectral radius < 1), never at an effort limit, with a step MAE
# no worse than the target (within match_tolerance).

screenshot_duration: 2.0  # s of the step drawn before the Meshcat screenshot (its last frame)
decimate: 10              # error traces kept for the figures: every 10th control step

# --quick: shortened runs of one arm that check the pipeline (not the results; no screenshots).
quick:
  arms: [twodofs]
  step_duration: 0.4
  schedule_duration: 0.4
  max_search_steps: 0
  screenshots: false

# Descriptions of example-robot-data that are not shipped: loading each (as typed changes of
# the scenario named by `like`) gives the one-line error the report quotes.
refused:
  ur5:
    like: ur10
    why: its wrist inertias
    robot.arm.model: package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
  double_pendulum:
    like: twodofs
    why: its joint limits are [0, 0]
    robot.arm.model: package://example-robot-data/robots/double_pendulum_description/urdf/double_pendulum_continuous.urdf
    robot.arm.joints: [joint1, joint2]
    robot.arm.base: base_link
    robot.arm.effort_limits: [2.0]
    robot.arm.goals: {a: [0.6, -0.4]}
    task.target: [0.6, -0.4]
    robot.initial_position: [0.0, 0.0]
