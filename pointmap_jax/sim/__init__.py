"""MJX kitchen simulation: scene generation, robot, cameras, the batched RGB-D renderer, tasks."""
