"""Running a simulation: the runner, its stages and writers, checkpoints."""
