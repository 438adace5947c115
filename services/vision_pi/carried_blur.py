"""A tracker's blur carried from the last frame (:class:`~skyhold.vision_pi.detection.BlurHint`),
checked on this frame by the step + ramp search at it and its two neighbours (px)
before it replaces the search over blurs (:func:`_blur_trials`)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.blur_median import median_blur
from skyhold.vision_pi.detection import BlurHint
from skyhold.vision_pi.edge_blur import DirectionalBlur
from skyhold.vision_pi.step_ramp import _BLUR_FLOOR_PX, _best_blur, _step_ramp_search

FloatArray = NDArray[np.float64]


#: ratio between a carried blur and its two neighbours tried on the next frame (the
#: finer spacing of :func:`~skyhold.vision_pi.step_ramp.step_ramp_blurs`)
_BLUR_BRACKET = 1.25
#: rays of a carried blur's check (as many as
#: :func:`~skyhold.vision_pi.step_ramp.step_ramp_edges`' search)
_BLUR_CHECK_RAYS = 24


def _blur_trials(
    prior: BlurHint | None,
    blurs: tuple[float, ...],
    image: NDArray[np.float32],
    rays: FloatArray,
    centre: tuple[float, float],
    sr_args: Mapping[str, object],
) -> tuple[tuple[float, ...], DirectionalBlur | None]:
    """The blurs (px) for this frame's :func:`~skyhold.vision_pi.step_ramp.step_ramp_edges` (one: no
    search) and the directional model it is to use, given the blur carried from the last frame (a
    tracker's, None: none) and this frame's range ``blurs``
    (:func:`~skyhold.vision_pi.step_ramp.step_ramp_blurs`); ``rays``, ``centre`` and ``sr_args``
    (reach, search_on, full_model) as that call's.

    The PSF changes over seconds (seeing, focus), so the carried blur is close to
    this frame's, but one measurement can be off (a mare on the limb fitted 0.31 px on
    a 1.04 px limb at a lock) and, echoed back unchecked, it held that error on every
    tracked frame until the next full search (0.40 px on a half Moon at 2592x1944,
    0.04-0.10 re-measured). So it is checked against this frame: the step + ramp
    search at it and its neighbours x / 1.25 (the search's rays, on the windows of a
    search over all of ``blurs``, so the blurs compare as they would there); the best
    of the three is this frame's blur, unless it is an end of the bracket (not the
    floor): the minimum may lie beyond, so the whole range is searched. No directional
    fit on the bracket (three blurs cannot range the 1.44 ratio it resolves; a round
    blur carried means the last search resolved none): a smear is found by the whole
    search, as before. A directional model is used as carried, as is a blur already
    checked (:attr:`BlurHint.checked`: this costs a 3-blur search, ~0.3 ms at
    2592x1944, 4 % of a tracked half Moon, once per blur found); a blur without the
    step + ramp fit (NaN) or outside this frame's range: the whole range."""
    if prior is None or not blurs[0] <= prior.edge_sigma <= blurs[-1]:
        return blurs, None
    if prior.directional is not None:
        return (prior.edge_sigma,), prior.directional
    s = prior.edge_sigma
    if prior.checked:
        return (s,), None  # confirmed on the frame it was carried to
    bracket = tuple(sorted({max(_BLUR_FLOOR_PX, s / _BLUR_BRACKET), s, s * _BLUR_BRACKET}))
    search_on = sr_args.get("search_on")
    pool = search_on if isinstance(search_on, np.ndarray) else rays
    sub = pool[:: max(1, pool.shape[0] // _BLUR_CHECK_RAYS)]
    found = _step_ramp_search(
        image,
        sub,
        centre,
        bracket,
        reach=float(sr_args["reach"]),  # type: ignore[arg-type]
        full_model=bool(sr_args["full_model"]),
        window_sigma=blurs[-1],
    )
    # the same rule as the search's (median_choice: the blur most rays fit best), on
    # the bracket's grid (a carried blur stays the one carried unless another fits)
    choice = median_blur(found.sse, found.ok) if sr_args.get("median_choice") else None
    k = _best_blur(found)[0] if choice is None else choice
    if k == len(bracket) - 1 or (k == 0 and bracket[0] > _BLUR_FLOOR_PX):
        return blurs, None  # the best blur may lie beyond the bracket: search them all
    return (bracket[k],), None
