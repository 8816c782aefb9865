"""The experiment (DESIGN.md §7, the report's Section VIII): the same cores as the
services, composed in one process under the simulated clock (lockstep), fast and
deterministic; metrics J_true (eq. 8) and estimator energy; reports and plots."""
