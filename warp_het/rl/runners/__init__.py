"""Env runners: rollout buffers, the EnvRunner, and the inline / process / Ray backends that host it."""
