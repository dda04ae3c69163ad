# @package env
# panda-gym semantics on MuJoCo (torchrl_varcur.envs): 50-step episodes (no success
# termination, as panda-gym 2.0.4), 25 Hz control.
name: PandaReach
