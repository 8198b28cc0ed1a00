"""Reference entries of the benchmark: analytic baselines (``baselines.analytic``) and,
later, the learned baselines of the paper (GBND, ParticleFormer, PGND, PTv3)."""
