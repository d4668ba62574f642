"""EvoGym's soft-body physics in Taichi."""
