"""UKF state fusion with delayed, contract-dependent VO measurements (issue 5).

core.FusionCore (messages in, StateEstimates out) over delayed_filter.DelayedFilter
(history + roll-back/re-propagation) over ukf.BatchedUKF (filterpy's UKF, vectorised
sigma-point functions) with model.py's IMU-driven process model. node.FusionNode wires
it to the bus.
"""
