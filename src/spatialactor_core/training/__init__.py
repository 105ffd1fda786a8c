"""Training: targets, SE(3) augmentation, the optimisation loop, checkpoints and resumption."""
