"""A partial Moon's start circle from the convex hull of its edge points (session 12,
``crem``).

The detector's first limb circle starts from the lit part's minimum enclosing circle.
For a crescent whose cusps fall below the threshold (Minnaert's dim cusps, a 2-3 px
blur, phases near 150 deg) the lit limb spans less than 180 deg; the enclosing circle
is then the one on the cusps' chord as diameter, 3-8 px inside the limb at its middle
and centred on the lit side. The limb circle's tolerance band (1 px in, 3 px out)
holds only the two cusps' points there (12-15 of 74-109), and a circle through two
clusters is free along their bisector: it ended 7-52 px from the centre, and the frame
was refused by the lit-part test or found 10 px off.

The hull of the edge points is the lit limb and the cusps' chord (a crescent's
terminator bends the same way as its limb, so it lies inside), so a circle through
the hull's vertices is the lit limb's (the chord adds its two end points only).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.circle_fit import kasa_circle

FloatArray = NDArray[np.float64]

#: below this share of the edge points, the first limb circle is taken for the cusps'
#: (session 12, main's code on the class check's 500 crescents, 100-150 deg, r 15-40 px,
#: maria, 0-3 px blur, seeds 912731/912732: it held 0.10-0.23 of them on 25 frames, all
#: under 1.7-3.0 px blur, then 0.30 once and 0.50 or more; on 240 full, 45 deg gibbous
#: and half Moons of the same kind 0.25 once, a half Moon, else 0.43 or more): a limb
#: is about half of the edge points or more
CUSPS_ONLY_FRACTION = 0.3


def hull_vertices(points: FloatArray) -> FloatArray:
    """The (N, 2) ``points`` on their convex hull, in hull order."""
    hull = cv2.convexHull(points.astype(np.float32), returnPoints=False)
    return points[np.asarray(hull, dtype=np.int64).reshape(-1)]


def hull_circle(points: FloatArray) -> tuple[float, float, float] | None:
    """The start circle through the convex hull's vertices of ``points``: their
    algebraic circle (:func:`~skyhold.vision_pi.circle_fit.kasa_circle`; None if the
    hull has fewer than 5 vertices)."""
    hull = hull_vertices(points)
    if hull.shape[0] < 5:
        return None
    return kasa_circle(hull)
