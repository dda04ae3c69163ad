# @package variant
# Spec section 6 - Estimated Variance (eq. 10-11): pooled with a variance network.
name: ev
entropy_coeff: 0.0  # c2
variance_coeff: 0.06  # c3 (0: no variance term)
signal: ev  # absolute | noise | tv | ev | null
division: none  # none | signed | abs | signed_batch_mean (eq. 12)
