"""Preference learning (RLHF): segments, label store, scripted teachers, reward model, labelling page."""
