"""Storage: checksummed checkpoints, the layout of a reproduce run, where a result was made, and
the shipped models."""
