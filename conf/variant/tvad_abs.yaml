# @package variant
# Spec section 6 - True Variance divided by |A| (the thesis' stated intent).
name: tvad_abs
entropy_coeff: 0.0  # c2
variance_coeff: 0.06  # c3 (0: no variance term)
signal: tv  # absolute | noise | tv | ev | null
division: abs  # none | signed | abs | signed_batch_mean (eq. 12)
