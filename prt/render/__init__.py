"""Rendering: the visibility buffer, one frame (shade, interpolate, background), display
images, and relighting animations."""
