# No port-Hamiltonian stage (identity): the actor head reads the encoder features only (NaviSTAR, NaviSTAR+Diff).
_target_: navidiff.models.factory.make_no_ph  # builder returning None: nothing is inserted between encoder and head
