"""Evaluating NavNet in closed loop: privileged ablations around the policy."""
