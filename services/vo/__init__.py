"""Contract visual odometry and the truth-injected contract estimator (DESIGN.md §1, §5; the
report's Section III). The profiler that makes their error-delay curve is services/profiler."""
