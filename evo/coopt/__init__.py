"""Brain-body co-optimization: the algorithms, the driver that runs them in batches, their records."""
