# @package variant
# Spec section 6 - plain PPO with entropy bonus c2 = 0.01.
name: original_entropy
entropy_coeff: 0.01  # c2
variance_coeff: 0.0  # c3 (0: no variance term)
signal: null  # absolute | noise | tv | ev | null
division: none  # none | signed | abs | signed_batch_mean (eq. 12)
