"""What the tests share: helpers, scene builders and oracles (no tests live here).

``tests/conftest.py`` sits at the root of ``tests/``, so pytest's default ("prepend")
import mode puts ``tests/`` on ``sys.path`` and every test module, in whatever folder,
imports this package as ``support``::

    from support import gauss_sphere, scene_mesh
    from support.reference_tracer import ReferenceTracer

Modules: ``sphere`` (directions, quadrature, quaternions), ``scenes`` (meshes and scene
meshes), ``paths`` (repository folders), ``interrupt`` (Ctrl-C from a progress callback,
and a child process that Ctrl-C reaches), ``chisquare`` (goodness of fit of sampled
directions, needs scipy), ``reference_tracer`` (an independent path tracer),
``sh_oracle`` (an independent real-SH formula), ``golden`` (the image-regression cases,
also used by tools/update_goldens.py), ``js`` (node against the pinned npm packages in
``tests/js``) and ``cpca`` (transfer and checks shared by the CPCA kind tests).
A test module never imports another test module: what two of them need goes here.
"""

from support.interrupt import ctrl_c_able, interrupt_after
from support.paths import DATA, ENVMAPS, GRACE, ROOT, SCENES, TESTS
from support.scenes import (
    integrating_sphere,
    ray_stress_mesh,
    scene_mesh,
    sphere_on_ground,
    unit_sphere,
    unshadowed,
)
from support.sphere import QuadricSky, gauss_sphere, poly_sky, project, quat_angle, random_dirs, random_quat

__all__ = ["DATA", "QuadricSky", "ENVMAPS", "GRACE", "ROOT", "SCENES", "TESTS", "gauss_sphere",
           "integrating_sphere", "ctrl_c_able", "interrupt_after", "poly_sky", "project", "quat_angle",
           "random_dirs",
           "random_quat", "ray_stress_mesh", "scene_mesh", "sphere_on_ground", "unit_sphere", "unshadowed"]
