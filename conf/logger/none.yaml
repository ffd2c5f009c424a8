# No metrics logging (the progress bar and the checkpoints remain).
_target_: navidiff.train.logging.make_logger  # builder, called as make_logger(cfg.logger, run_dir, config)
csv: false  # no CSV
wandb: false  # no Weights & Biases
