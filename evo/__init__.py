"""evo: controllers, brain trainers, co-optimizers and run records for voxtaichi robots."""
