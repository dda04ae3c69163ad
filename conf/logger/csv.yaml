# @package logger
# TorchRL's CSVLogger, writing under <run_dir>/logs.
backend: csv
