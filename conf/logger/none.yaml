# @package logger
# No TorchRL logger: metrics.csv and summary.json are still written.
backend: none
