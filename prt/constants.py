"""Precision constants of the offline precompute, each with the reason for its value.

One place for every epsilon the mesh cleaner and the ray caster use (trimesh keeps its
tolerances the same way). Lengths are *relative*: they are multiplied by a length scale
of the scene (the bounding-box diagonal) so that a bunny in metres and a Cornell box in
millimetres behave the same.
"""

import numpy as np

#: Ray origins are pushed off the surface along the vertex normal by
#: ``RAY_OFFSET_FACTOR * scene_diagonal``. Embree (through embreex) fixes tnear = 0 and
#: works in float32, whose spacing is 2**-23 ~ 1.2e-7 of a coordinate's magnitude; the
#: watertight triangle test is exact in the projected plane but the hit distance carries
#: a few ulps of error, so a start point on the surface can re-hit its own triangles.
#: 1e-5 of the scene size is ~100 float32 ulps of the largest coordinate, far above
#: that noise, yet ~1/100 of a triangle edge of the 70k-face Stanford bunny, so no real
#: occluder is skipped.
RAY_OFFSET_FACTOR = 1e-5

#: Upper bound of the offset as a fraction of the vertex's longest incident edge: a small
#: object in a large scene (a 1 m statue on a 1 km ground plane) would otherwise get an
#: offset of 1e-5 of the kilometre, as large as its own contact shadows. 1e-2 is the
#: ratio the scene-relative offset has on the 70k-face bunny (above), so scenes whose
#: triangles are all larger than 1e-3 of the scene keep exactly that offset.
RAY_OFFSET_EDGE_FACTOR = 1e-2

#: Lower bound of the offset in float32 ulps of the vertex's own largest coordinate:
#: a scene far from the origin (large |p|, small diagonal) needs an offset that is still
#: representable as a change of the float32 origin. 64 ulps keeps a margin over the few
#: ulps of error in Embree's hit distance.
RAY_OFFSET_FLOOR_ULPS = 64.0

#: float32 machine epsilon, the unit of the floor above.
FLOAT32_EPS = float(np.finfo(np.float32).eps)

#: A triangle is degenerate when its area is below ``DEGENERATE_AREA * diagonal**2``.
#: Such faces have no reliable normal (the cross product is rounding noise: float64
#: products of coordinates carry ~1e-16 relative error, so areas below ~1e-14 of the
#: diagonal squared are noise after accumulation over a vertex fan) and Embree treats
#: zero-area triangles as never hit. 1e-14 removes only true slivers and repeated-index
#: faces.
DEGENERATE_AREA = 1e-14

#: Vertices closer than ``WELD_TOLERANCE * diagonal`` (per coordinate, by rounding to a
#: grid of that pitch) are welded into one. Duplicated seam vertices in real files (the
#: teapot's patch seams) are exact copies or differ by text-formatting round-off
#: (~1e-7 relative for 6-8 significant digits); 1e-7 catches those and is far below any
#: real feature.
WELD_TOLERANCE = 1e-7

#: A transform whose 3x3 part has |det| below this fraction of (largest entry)**3 is
#: rejected as non-invertible: the normal transform (inverse transpose) would amplify
#: rounding by more than 1e12.
SINGULAR_DET = 1e-12

#: Number of differently shifted base lattices per sample count (see prt.geometry.sampling): each
#: vertex uses one of them, rotated about its normal by its own angle.
N_BASE_SETS = 16
