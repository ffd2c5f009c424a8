# @package env.reward
# CrowdNav reward (crowd_nav/configs/env.config [reward]): +1 / -0.25, discomfort penalty, no progress term.
name: crowdnav  # navistar | crowdnav: which terms the env computes
success_reward: 1.0  # CrowdNav success_reward
collision_penalty: -0.25  # CrowdNav collision_penalty
discomfort_dist: 0.2  # m, CrowdNav discomfort_dist
discomfort_scale: 0.5  # CrowdNav discomfort_penalty_factor: (d_min - 0.2) * 0.5 * dt
progress_scale: 0.0  # CrowdNav has no progress shaping
