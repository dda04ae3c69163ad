# @package variant
# Spec section 6 - Noise: sigma_hat ~ U(0, 1) from its own generator.
name: noise
entropy_coeff: 0.0  # c2
variance_coeff: 0.06  # c3 (0: no variance term)
signal: noise  # absolute | noise | tv | ev | null
division: none  # none | signed | abs | signed_batch_mean (eq. 12)
