"""Contract MPC (the report's Sections IV-VI and Appendix X-XI): discretisation with the
estimation delay, constraint tightening and invariant sets, RAMPC / SAMPC / baselines /
error-aware contract selection on OSQP, reference trajectories, safety fallbacks."""
