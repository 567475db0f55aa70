"""Offscreen rendering (EGL or OSMesa) and H.264 video; OpenGL is probed only when something renders."""
