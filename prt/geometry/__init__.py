"""Geometry: meshes and their normals, the world mesh of a scene and its twin layer, ray
origins, the Embree adapter, the camera, rotations, and sphere sampling."""
