"""Registration, odometry, pose graphs, degeneracy and trajectory errors."""
