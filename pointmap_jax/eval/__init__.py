"""Evaluation: batched closed-loop rollouts, success accounting, paper-style tables, videos."""
