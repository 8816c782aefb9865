"""The profiler: records flights (synthetic, lockstep SITL, or from the bus), runs the contract
VO over them in every mode and writes the contract profile, the error-delay curve of
DESIGN.md §5 (the report's Section VII). It sits above the services it measures
(vo, sim, experiment) and nothing below imports it."""
