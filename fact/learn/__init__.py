"""The classifier: network, losses, feature shards, dataset builds, training, trees, weights files."""
