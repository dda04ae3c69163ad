"""The tasks' numbers in plain Python: a run's record is labelled against them
(:func:`torchrl_varcur.records.labels.env_label`) and the analysis computes with them
without loading MuJoCo."""

DISTANCE_THRESHOLD = 0.05  # success within 5 cm
GOAL_RANGE = 0.3  # goals in a square (Push) or box (Reach) of this side [m], panda-gym's
OBJECT_RANGE = 0.3  # Push's cube starts uniform in a square of this side [m]

# dense: the decoy is worth -delta per step, the goal 0. 0.05 from the calibration
# (docs/results/decoy_calibration/): plain PPO ends trapped in 7 of 10 seeds, and the
# scripted goal policy earns about twice the scripted decoy policy's return.
DECOY_DELTA = 0.05
DECOY_DELTA_SPARSE = 0.5  # sparse: -delta_s within the threshold of the decoy
DECOY_DISTANCE = (0.08, 0.12)  # from the start TCP [m]
DECOY_GOAL_DISTANCE = (0.22, 0.28)
DECOY_MIN_ANGLE = 135.0  # degrees between the decoy's and the goal's directions, from the start
# Both points inside this box (reachable by the arm, above the table) [m].
DECOY_WORKSPACE = ((-0.2, -0.2, 0.03), (0.2, 0.2, 0.35))
#: The decoy task's keys and their defaults (what a run is labelled against).
DECOY_DEFAULTS = {
    "delta": DECOY_DELTA,
    "delta_sparse": DECOY_DELTA_SPARSE,
    "decoy_distance": DECOY_DISTANCE,
    "goal_distance": DECOY_GOAL_DISTANCE,
    "min_angle": DECOY_MIN_ANGLE,
}
