# UCY zara1 (Crowds-by-Example, crowds_zara01): shop-front sidewalk seen from above, people walk
# along x in a band y = 2.5..7.5 m. The robot walks the length of the sidewalk, with or against
# the flow (direction drawn per episode). See docs/replay.md.
files: [zara1/crowds_zara01.txt]  # recording(s), relative to env.replay.data_dir
time_base: 0.4  # s of real time per row step (Social-GAN file: 2.5 Hz, every benchmark's reading)
frame_step: 10  # frame ids between consecutive rows of one pedestrian (checked at load)
region: [-1.0, 16.0, -1.0, 13.0]  # crop [x_min, x_max, y_min, y_max], m: the whole camera view (nothing cut)
robot:  # robot start and goal across the walkable region
  start: [0.5, 5.0]  # m, left end of the sidewalk band
  goal: [14.5, 5.0]  # m, right end (14 m away)
  swap_prob: 0.5  # per-episode probability of walking goal -> start instead
  jitter: [0.0, 1.5]  # m, half-widths of the uniform per-axis jitter of start and goal (across the band)
