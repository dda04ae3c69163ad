# @package variant
# Spec section 6 - True Variance (eq. 9): variance of the segment's remaining rewards.
name: tv
entropy_coeff: 0.0  # c2
variance_coeff: 0.06  # c3 (0: no variance term)
signal: tv  # absolute | noise | tv | ev | null
division: none  # none | signed | abs | signed_batch_mean (eq. 12)
