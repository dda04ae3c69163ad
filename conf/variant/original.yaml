# @package variant
# Spec section 6 - plain PPO without entropy (AngoraPy defaults).
name: original
entropy_coeff: 0.0  # c2
variance_coeff: 0.0  # c3 (0: no variance term)
signal: null  # absolute | noise | tv | ev | null
division: none  # none | signed | abs | signed_batch_mean (eq. 12)
