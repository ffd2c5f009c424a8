# No training: the run evaluates the non-learned robot policy of the `policy` group (ORCA, social force, linear) on
# the test protocol into run_dir, so that Table I sweeps treat every method alike (recipes/train.py experiment=orca).
name: none  # algorithm name: recipes/train.py dispatches on it
