# @package env.reward
# NaviSTAR reward (design.md section 4): terminal +10 / -20, discomfort penalty, progress shaping.
name: navistar  # navistar | crowdnav: which terms the env computes
success_reward: 10.0  # reward when the robot reaches its goal (terminates)
collision_penalty: -20.0  # reward on collision with a human or obstacle (terminates); must be <= 0
discomfort_dist: 0.25  # m, penalty when the boundary distance d_min < discomfort_dist
discomfort_scale: 10.0  # penalty (d_min - discomfort_dist) * scale * dt
progress_scale: 2.0  # else scale * (previous distance to goal - distance to goal)
