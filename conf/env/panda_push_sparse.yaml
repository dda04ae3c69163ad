# @package env
# panda-gym v3 semantics on MuJoCo (torchrl_varcur.envs): 50-step episodes, 25 Hz control.
name: PandaPush
