# @package form
# Spec section 1 - what the thesis code computed (spec section 6, last paragraph).
name: thesis_as_run
placement: objective  # advantage | reward | objective
tv_trace_decay: kappa_lmbda  # none: eq. 9 v_t | kappa_lmbda: discounted as run
division_override: signed_batch_mean  # replaces signed/abs divisions (as-run: signed_batch_mean)
count_target: as_run  # remaining (fixed point) | as_run (n + N_t + N_t1)
network_loss_scale: c3  # none | c3 (as-run, / mean(A) with a division)
truncation_as_termination: true
