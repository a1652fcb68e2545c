"""prt 0.1's ``prt.envmap.load`` and ``prt.envmap.project``, kept for code written against
it. The environment-map module is :mod:`prt.lighting.envmap`; use it in new code."""

from prt.lighting.envmap import load, project

__all__ = ["load", "project"]
