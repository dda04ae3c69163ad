"""Hydra launcher plugins of ``torchrl_varcur`` (Hydra finds plugins under ``hydra_plugins``)."""
