# @package env
# PandaReachDecoy, sparse (spec section 11): 0 within 5 cm of the goal, -delta_sparse within
# 5 cm of the decoy, else -1. Distances as panda_reach_decoy.
name: PandaReachDecoy
delta_sparse: 0.5
decoy_distance: [0.08, 0.12]
goal_distance: [0.22, 0.28]
min_angle: 135.0
