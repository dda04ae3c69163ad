# @package env
# panda-gym v3 semantics on MuJoCo (torchrl_varcur.envs): 50-step episodes, 25 Hz control.
name: PandaPush
num_threads: 1   # threads stepping the physics copies (MuJoCo releases the GIL); the result does not depend on it
