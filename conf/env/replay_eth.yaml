# Real-crowd replay: ETH/BIWI ETH-univ (building entrance, original-rate annotation, 773 s, up to 27 people at once).
# Humans follow the recorded tracks (envs/replay/eth.yaml), the robot crosses the scene; docs/replay.md.
defaults:  # inherit every field of env/navistar.yaml (robot, reward, time step, collision check)
  - navistar  # conf/env/navistar.yaml
  - _self_  # the fields below override it
# Unused by replay: scenario, circle_radius, square_width, start_noise, goal changes, orca, sf.
human_policy: replay  # humans follow recorded tracks and never react to the robot
num_humans: 27  # agent slots = N_max of eth (most people present at once, a slot emptied for >= 1 step before reuse)
time_limit: 50.0  # s, as navistar; every episode fits inside one recording (random start offset per episode)
replay:  # the recorded crowd
  scene: eth  # envs/replay/eth.yaml: recording file(s), time base, crop, robot start and goal
  data_dir: ../shared/data/ethucy  # ETH/UCY folder; a relative path resolves against the repo root, not the CWD
