# @package env
# PandaReach with a deceptive local optimum (spec section 11): a decoy 0.08-0.12 m from the
# start, worth -delta per step, and the goal 0.22-0.28 m away on the other side (at least
# 135 degrees from the decoy's direction), worth 0. Dense reward -min(|x-g|, |x-d| + delta).
# delta 0.05 is the calibration's (docs/results/decoy_calibration/): frozen, a study does not tune it.
name: PandaReachDecoyDense
delta: 0.05
decoy_distance: [0.08, 0.12]
goal_distance: [0.22, 0.28]
min_angle: 135.0
