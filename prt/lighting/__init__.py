"""Lighting: environment-map layouts, loading and lookup, exact SH projection, and the
map -> SH -> rotation -> window pipeline of ``prt light``."""
