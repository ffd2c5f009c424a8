# Metrics of every training iteration as CSV rows in <run_dir>/train.csv (navidiff's own resume-aware writer).
_target_: navidiff.train.logging.make_logger  # builder, called as make_logger(cfg.logger, run_dir, config)
csv: true  # write <run_dir>/train.csv
wandb: false  # no Weights & Biases
