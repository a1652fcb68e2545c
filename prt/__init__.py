"""prt: spherical-harmonics precomputed radiance transfer.

Data flows one way: scene -> transfer -> lighting -> shade -> image.
See ``docs/ARCHITECTURE.md`` for the module map and ``docs/CONVENTIONS.md`` for the
user-visible conventions (SH basis, lat-long mapping, camera, rotations, radiometry).
"""

__version__ = "0.1.0"

#: Name of the convention set every file prt writes is tagged with. Bump it whenever a
#: user-visible convention (basis, sign, mapping, units) changes.
CONVENTION = "prt-sh-real-noCS-yup-v1"
