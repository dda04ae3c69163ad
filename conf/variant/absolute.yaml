# @package variant
# Spec section 6 - Absolute: sigma_hat = |r_t|.
name: absolute
entropy_coeff: 0.0  # c2
variance_coeff: 0.06  # c3 (0: no variance term)
signal: absolute  # absolute | noise | tv | ev | null
division: none  # none | signed | abs | signed_batch_mean (eq. 12)
