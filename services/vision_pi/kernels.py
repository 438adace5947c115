"""Vision's compiled (numba) kernels as one set: the detector's step + ramp edge search
and Tukey circle, and the disc refine's Tukey circle and terminator test. Loaded by the
vision service on a thread at start, and by the demo before it starts vision (so
numba's cache has them).
"""

from __future__ import annotations

from skyhold.vision_pi import circle_fit, detector, disc_refine


def warm_up() -> None:
    """Load the kernels now rather than on the first frames (on a fresh install: compile
    them, ~11 s of one core here with an empty NUMBA_CACHE_DIR, the circles 6.9 s of
    it; then 0.7-1.7 s from numba's cache); a no-op without numba. Raises if a kernel
    does not compile (the numpy versions give the same results)."""
    detector.warm_up()
    circle_fit.warm_up()
    disc_refine.warm_up()


def use(compiled: bool) -> None:
    """Run the compiled kernels (where numba has them), or their numpy versions."""
    detector.use_search(compiled)
    circle_fit.use_kernels(compiled)
    disc_refine.use_kernels(compiled)
