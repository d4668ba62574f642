"""Controller trainers for fixed bodies: the paper's AFPO, PGPE (evotorch) and gradients through the physics."""
