# UCY univ (Crowds-by-Example, students001 + students003): a dense university square (mean 33-49,
# up to 75 people at once), walking in every direction. The two files are separate recordings:
# an episode lies inside one of them. The robot crosses the square along x. See docs/replay.md.
files: [univ/students001.txt, univ/students003.txt]  # recording(s), relative to env.replay.data_dir
time_base: 0.4  # s of real time per row step (Social-GAN files: 2.5 Hz)
frame_step: 10  # frame ids between consecutive rows of one pedestrian (checked at load)
region: [-1.0, 16.0, -1.0, 14.5]  # crop [x_min, x_max, y_min, y_max], m: the whole camera view (nothing cut)
robot:  # robot start and goal across the walkable region
  start: [0.5, 7.0]  # m, left edge of the square
  goal: [14.5, 7.0]  # m, right edge (14 m away)
  swap_prob: 0.5  # per-episode probability of walking goal -> start instead
  jitter: [0.0, 2.0]  # m, half-widths of the uniform per-axis jitter of start and goal
