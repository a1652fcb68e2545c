"""Shading: per-vertex outgoing radiance from transfer and lighting, every frame."""
