"""Polylines as few vertices as a picture needs: the reference path and tip trace of a video.

Each drawn segment is a geom and a draw call, so :func:`simplify_polyline` keeps only the vertices
that hold every dropped sample within a tolerance of the segment drawn in its place; a video sets
that tolerance to :data:`POLYLINE_TOLERANCE_PX` of a pixel where its camera sees the line nearest.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["POLYLINE_TOLERANCE_PX", "simplify_polyline"]

#: How far a drawn polyline may pass from the samples it stands for, in pixels of the image.
POLYLINE_TOLERANCE_PX = 0.25


def simplify_polyline(points: NDArray, tolerance_m: float) -> NDArray:
    """Indices of the vertices of ``points`` (N x 3) [m] that keep every dropped point within ``tolerance_m``
    of the segment between the kept vertices around it (Ramer-Douglas-Peucker); the first and last always."""
    points = np.asarray(points, dtype=float)
    if len(points) < 3:
        return np.arange(len(points))
    keep = np.zeros(len(points), dtype=bool)
    keep[[0, -1]] = True
    spans = [(0, len(points) - 1)]
    while spans:
        a, b = spans.pop()
        if b <= a + 1:
            continue
        chord, rel = points[b] - points[a], points[a + 1:b] - points[a]
        length = float(np.linalg.norm(chord))
        dist = np.linalg.norm(np.cross(rel, chord / length) if length > 0 else rel, axis=1)
        k = int(np.argmax(dist))
        if dist[k] > tolerance_m:
            keep[a + 1 + k] = True
            spans += [(a, a + 1 + k), (a + 1 + k, b)]
    return np.flatnonzero(keep)
