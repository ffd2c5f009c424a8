# @package _global_
# Table I on navidiff's env: every method trained (or, for ORCA / social force, just evaluated) under identical
# conditions (conf/experiment/navistar.yaml's setting and budget), 3 seeds, each evaluated at 5 / 10 / 15 humans.
#   python recipes/train.py -m sweep=table1                                        # 10 methods x 3 seeds, sequential
#   python recipes/train.py -m sweep=table1 hydra/launcher=submitit_slurm           # the same on a Slurm cluster
#   python recipes/table.py outputs/table1/*/seed* outputs/table1/navidiff/seed*/pretrain --out outputs/table1/table.md --chart outputs/table1/fig3.png
# Learned methods train at 10 humans (env.num_humans) and are tested at eval.humans; every run keeps its
# config.yaml beside its metrics.json. NaviDIFF runs its full pipeline (PPO pre-training, then RLHF + SAC) and trains
# with per-episode preferences (experiment=navidiff); every row is tested at the same fixed preference,
# eval.test_preference (conf/config.yaml: 0.25 m, no side, full speed), on the same test episodes.
output_dir: outputs/table1  # run folders outputs/table1/<experiment>/seed<seed>
hydra:  # the sweep itself
  sweeper:  # basic sweeper (or any launcher: hydra/launcher=submitit_local | submitit_slurm | ray)
    params:  # what varies
      experiment: orca,social_force,cadrl,sarl,rgl,dsrnn,navistar,navistar_ph,navistar_diff,navidiff  # ten methods
      seed: 0,1,2  # seeds
