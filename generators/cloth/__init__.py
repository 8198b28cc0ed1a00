"""Cloth (towels, t-shirts, shorts). This release has the procedural garment meshes
(:mod:`generators.cloth.garments`); the Newton simulation and ``pz generate cloth`` follow."""
