# @package logger
# TorchRL's TensorboardLogger under <run_dir>/logs (pip install tensorboard).
backend: tensorboard
