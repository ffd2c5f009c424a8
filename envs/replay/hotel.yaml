# ETH/BIWI hotel (biwi_hotel): street in front of a hotel with a tram stop, people walk along y
# in a strip x = 0.5..4 m; many wait. The robot walks the length of the strip. See docs/replay.md.
files: [hotel/biwi_hotel.txt]  # recording(s), relative to env.replay.data_dir
time_base: 0.4  # s of real time per row step (annotated every 10 frames of 25 fps video)
frame_step: 10  # frame ids between consecutive rows of one pedestrian (checked at load)
region: [-4.0, 5.0, -11.0, 5.0]  # crop [x_min, x_max, y_min, y_max], m: the whole camera view (nothing cut)
robot:  # robot start and goal across the walkable region
  start: [2.0, -9.0]  # m, bottom end of the strip
  goal: [2.0, 3.5]  # m, top end (12.5 m away)
  swap_prob: 0.5  # per-episode probability of walking goal -> start instead
  jitter: [1.0, 0.0]  # m, half-widths of the uniform per-axis jitter of start and goal (across the strip)
