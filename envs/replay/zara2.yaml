# UCY zara2 (Crowds-by-Example, crowds_zara02): the same sidewalk as zara1, busier, with a group
# standing near x = 6.5 m; people walk along x in a band y = 3.5..8.5 m. See docs/replay.md.
files: [zara2/crowds_zara02.txt]  # recording(s), relative to env.replay.data_dir
time_base: 0.4  # s of real time per row step (Social-GAN file: 2.5 Hz)
frame_step: 10  # frame ids between consecutive rows of one pedestrian (checked at load)
region: [-1.0, 16.0, -1.0, 14.5]  # crop [x_min, x_max, y_min, y_max], m: the whole camera view (nothing cut)
robot:  # robot start and goal across the walkable region
  start: [0.5, 6.0]  # m, left end of the sidewalk band
  goal: [14.5, 6.0]  # m, right end (14 m away)
  swap_prob: 0.5  # per-episode probability of walking goal -> start instead
  jitter: [0.0, 1.5]  # m, half-widths of the uniform per-axis jitter of start and goal
