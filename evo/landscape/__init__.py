"""The morphology-fitness landscape: the sweep, its records and shards, checks, the paper's files."""
