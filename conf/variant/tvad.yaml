# @package variant
# Spec section 6 - True Variance with signed advantage division (eq. 12).
name: tvad
entropy_coeff: 0.0  # c2
variance_coeff: 0.06  # c3 (0: no variance term)
signal: tv  # absolute | noise | tv | ev | null
division: signed  # none | signed | abs | signed_batch_mean (eq. 12)
