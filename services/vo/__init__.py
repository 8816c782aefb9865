"""Contract visual odometry, the truth-injected contract estimator, and the profiler
that makes the error-delay curve (DESIGN.md §1, §5; the report's Sections III and VII)."""
