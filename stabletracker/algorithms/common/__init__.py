"""Pieces every algorithm shares: networks, observation normalisation, checkpoints, logging."""
