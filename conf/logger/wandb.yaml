# Weights & Biases (pip install 'navidiff[wandb]') plus the CSV; offline unless logger.mode=online.
_target_: navidiff.train.logging.make_logger  # builder, called as make_logger(cfg.logger, run_dir, config)
csv: true  # also write <run_dir>/train.csv
wandb: true  # log every iteration to wandb (files under <run_dir>/wandb)
project: navidiff  # wandb project
entity: null  # wandb entity (team or user); null = the account's default
group: null  # wandb group, e.g. one per sweep
tags: []  # wandb tags
mode: offline  # offline (default: never waits for a server) | online (needs a key and network) | disabled
