"""Evaluation: exactly-N-episode rollouts of policies in the batched environment."""
