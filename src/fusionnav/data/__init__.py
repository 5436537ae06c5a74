"""Episodes on disk, the training dataset and its preprocessing."""
