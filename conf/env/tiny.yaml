# Small, fast env for tests: 3 humans + 1 static obstacle on a 2 m circle, 5 s episodes (20 steps).
defaults:  # inherit every field of env/navistar.yaml
  - navistar  # conf/env/navistar.yaml
  - _self_  # the fields below override it
time_limit: 5.0  # s, 20 steps; the 4 m crossing takes 4 s at full speed, so success is reachable
num_humans: 3  # few humans keep tests fast
num_static: 1  # exercises the static-obstacle path (placed in [-1, 1]^2)
circle_radius: 2.0  # m, small circle: humans interact within a few steps
square_width: 4.0  # m, small square for scenario=square_crossing overrides
goal_change_interval: 1.0  # s, exercises goal re-drawing within an episode
