"""Training: PPO configs and presets, the trainer, checkpoints."""
