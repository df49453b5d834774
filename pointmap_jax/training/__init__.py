"""Training: configs, sharding, optimizer, train step, checkpoints, weight loading, the train loop."""
