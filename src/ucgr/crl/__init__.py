"""Contrastive RL backbone: networks, losses, and the trajectory replay buffer."""
