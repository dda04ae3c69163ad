# @package logger
# TorchRL's WandbLogger (pip install wandb); offline by default, files under <run_dir>/logs.
backend: wandb
project: torchrl_varcur
offline: true
