"""Policies: foot height encoder, teacher and blind baseline as rsl_rl models, and export."""
