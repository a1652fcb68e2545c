"""File formats: OpenEXR and Radiance HDR images, TOML scenes, the transfer file (.npz)
and the lighting JSON. Each module reads and writes one format and validates what it
reads; none runs a pipeline stage."""
