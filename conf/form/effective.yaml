# @package form
# Spec section 1 - the variance term reaches the policy gradient through the advantage (default).
name: effective
placement: advantage  # advantage | reward | objective
tv_trace_decay: none  # none: eq. 9 v_t | kappa_lmbda: discounted as run
division_override: null  # replaces signed/abs divisions (as-run: signed_batch_mean)
count_target: remaining  # remaining (fixed point) | as_run (n + N_t + N_t1)
network_loss_scale: none  # none | c3 (as-run, / mean(A) with a division)
truncation_as_termination: false
