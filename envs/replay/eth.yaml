# ETH/BIWI ETH-univ (seq_eth): the entrance of an ETH building seen from above; people walk along x
# and converge at the door near (13, 5.5) m. We use the authors' original-rate annotation
# biwi_eth_orig_obsmat.txt (one row per 6 frame ids of 15 fps video = 0.4 s), not the Social-GAN
# biwi_eth.txt (rows 10 frame ids apart = 0.667 s, that most code misreads as 0.4 s, giving
# 2.29 m/s walkers): it is the annotation itself (no second interpolation, no 2-decimal rounding)
# and its time base is exact. See ../shared/data/ethucy/README.md section 4 and docs/replay.md.
files: [eth/biwi_eth_orig_obsmat.txt]  # recording(s), relative to env.replay.data_dir
time_base: 0.4  # s of real time per row step (authors' info.txt: 2.5 fps annotation)
frame_step: 6  # frame ids between consecutive rows of one pedestrian (checked at load)
region: [-8.0, 14.5, -3.5, 13.5]  # crop [x_min, x_max, y_min, y_max], m: the whole camera view (nothing cut)
robot:  # robot start and goal across the walkable region
  start: [-2.0, 5.0]  # m, the open side of the forecourt
  goal: [12.0, 5.5]  # m, just in front of the door (14 m away)
  swap_prob: 0.5  # per-episode probability of walking goal -> start instead
  jitter: [0.0, 1.0]  # m, half-widths of the uniform per-axis jitter of start and goal
