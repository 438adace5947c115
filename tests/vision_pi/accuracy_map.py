"""The three robustness suites at a glance (issue 14, item 1): every case's worst centre
error over its bound, as a figure and a summary.

    PYTHONPATH=. .venv/bin/python -m tests.vision_pi.accuracy_map \\
        [--out docs/img/vision-accuracy.png] [--json FILE] [--from FILE] [SUITE...]

SUITE is ``robust`` (test_robustness: ``detect()`` on render.py's scenes), ``tracking``
(test_robustness_tracking: the Tracker on the same classes) or ``optics``
(test_robustness_optics: render_optics.py's PSFs); default all three, ~5 min on one
core. The figure has a panel per suite: a row per class (or PSF), a column per phase and
camera mode, each cell coloured by worst error / bound on a log scale (a cell above 1 is
out of bound and outlined) and labelled with that ratio. The summary gives, per suite
and mode, the cases out of bound, and the worst error as an angle (rad per px of the
mode's :class:`~skyhold.camera_model.CameraModel`) against the 0.25 mrad tracking budget.
``--json`` also writes the cases' errors; ``--from`` draws from such a file without
measuring.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from skyhold import cli_args
from skyhold.camera_model import CameraModel

#: the platform's tracking budget (rad RMS, the paper's and issue 16's goal)
TRACKING_BUDGET_RAD = 0.25e-3
SUITES = ("robust", "tracking", "optics")


@dataclass(frozen=True)
class CaseResult:
    """One case of a suite: its frames' centre errors (px; inf for a frame not found)
    and the bound (px of the frame)."""

    suite: str
    kind: str
    phase: str
    mode: str
    bound: float
    errors: tuple[float, ...]

    @property
    def worst(self) -> float:
        """The largest error (px)."""
        return max(self.errors)

    @property
    def ratio(self) -> float:
        """Worst error over the bound (> 1: out of bound)."""
        return self.worst / self.bound

    @property
    def out(self) -> bool:
        return self.worst > self.bound

    @property
    def worst_rad(self) -> float:
        """The worst error as an angle (rad) at the mode's pixel scale."""
        return self.worst * CameraModel.for_mode(self.mode).rad_per_px


Errors = Callable[[str, str, str], Sequence[float]]


def _suite_cases(
    name: str,
) -> tuple[Sequence[str], Sequence[str], Sequence[str], dict[str, float], Errors]:
    """(kinds, phases, modes, bounds, errors(mode, kind, phase)) of a suite (imported
    here: the suites import the detector and the renderers)."""
    if name == "robust":
        from . import test_robustness as rob

        return rob.CLASSES, list(rob.PHASES), rob.MODES, rob.BOUND, rob.errors
    if name == "tracking":
        from . import test_robustness as rob
        from . import test_robustness_tracking as trk

        return rob.CLASSES, list(rob.PHASES), rob.MODES, rob.BOUND, trk.tracked_errors
    if name == "optics":
        from . import test_robustness_optics as opt

        def optics_errors(mode: str, kind: str, phase: str) -> Sequence[float]:
            return opt.errors(mode, kind, phase)  # type: ignore[arg-type]

        return opt.PSFS, list(opt.PHASES), opt.MODES, opt.BOUND, optics_errors
    raise ValueError(f"unknown suite {name!r} (suites: {', '.join(SUITES)})")


def measure(
    suites: Sequence[str], progress: Callable[[CaseResult], None] | None = None
) -> list[CaseResult]:
    """Every case of the suites named, on the suites' own seeds and frames."""
    out = []
    for name in suites:
        kinds, phases, modes, bound, errors = _suite_cases(name)
        for kind in kinds:
            for phase in phases:
                for mode in modes:
                    errs = tuple(float(e) for e in errors(mode, kind, phase))
                    res = CaseResult(name, kind, phase, mode, bound[phase], errs)
                    out.append(res)
                    if progress is not None:
                        progress(res)
    return out


def to_json(results: Sequence[CaseResult]) -> str:
    """The cases as a JSON list (inf written as null)."""
    rows = [
        {
            "suite": r.suite,
            "kind": r.kind,
            "phase": r.phase,
            "mode": r.mode,
            "bound_px": r.bound,
            "errors_px": [e if math.isfinite(e) else None for e in r.errors],
        }
        for r in results
    ]
    return json.dumps(rows, indent=1)


def from_json(text: str) -> list[CaseResult]:
    """The cases of :func:`to_json`'s text; ValueError naming what is wrong."""
    try:
        rows = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"not JSON: {exc}") from None
    if not isinstance(rows, list) or not rows:
        raise ValueError("expected a JSON list of cases, with at least one")
    out = []
    for i, row in enumerate(rows):
        try:
            errs = tuple(math.inf if e is None else float(e) for e in row["errors_px"])
            res = CaseResult(
                str(row["suite"]),
                str(row["kind"]),
                str(row["phase"]),
                str(row["mode"]),
                float(row["bound_px"]),
                errs,
            )
            CameraModel.for_mode(res.mode)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"case {i}: {exc!r}") from None
        if not errs or res.bound <= 0.0:
            raise ValueError(f"case {i}: no errors or a bound <= 0")
        out.append(res)
    return out


def summary(results: Sequence[CaseResult]) -> list[str]:
    """Per suite and mode: cases out of bound, and the worst error in px and urad."""
    lines = []
    for suite in dict.fromkeys(r.suite for r in results):
        rows = [r for r in results if r.suite == suite]
        n_out = sum(r.out for r in rows)
        lines.append(f"{suite}: {n_out} of {len(rows)} cases out of bound")
        for mode in dict.fromkeys(r.mode for r in rows):
            per = [r for r in rows if r.mode == mode]
            worst = max(per, key=lambda r: r.worst_rad)
            out = [f"{r.kind} {r.phase} {r.worst:.3f}" for r in per if r.out]
            lines.append(
                f"  {mode:>9}: {sum(r.out for r in per)} of {len(per)} out; worst "
                f"{worst.worst:.3f} px = {1e6 * worst.worst_rad:.0f} urad "
                f"({worst.kind} {worst.phase}; budget {1e6 * TRACKING_BUDGET_RAD:.0f})"
                + (f"; out: {', '.join(out)}" if out else "")
            )
    return lines


def draw(results: Sequence[CaseResult], path: Path) -> None:
    """The figure: a heat map of worst / bound per suite (PNG at ``path``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Rectangle

    suites = list(dict.fromkeys(r.suite for r in results))
    grids = []
    for suite in suites:
        rows = [r for r in results if r.suite == suite]
        kinds = list(dict.fromkeys(r.kind for r in rows))
        cols = list(dict.fromkeys((r.phase, r.mode) for r in rows))
        grids.append((suite, rows, kinds, cols))
    heights = [len(g[2]) + 2.5 for g in grids]
    width = max(len(g[3]) for g in grids)
    fig, axes = plt.subplots(
        len(grids),
        1,
        figsize=(1.0 + 0.75 * width, 0.42 * sum(heights)),
        gridspec_kw={"height_ratios": heights, "hspace": 0.45},
        squeeze=False,
    )
    norm = LogNorm(vmin=0.25, vmax=4.0)  # 1 (the bound) in the middle
    image = None
    for ax, (suite, rows, kinds, cols) in zip(axes[:, 0], grids, strict=True):
        cell = {(r.kind, r.phase, r.mode): r for r in rows}
        data = [[math.nan] * len(cols) for _ in kinds]
        for i, kind in enumerate(kinds):
            for j, (phase, mode) in enumerate(cols):
                res = cell.get((kind, phase, mode))
                if res is None:
                    continue
                ratio = min(max(res.ratio, 0.25), 4.0) if math.isfinite(res.ratio) else 4.0
                data[i][j] = ratio
                label = f"{res.ratio:.2f}" if math.isfinite(res.ratio) else "lost"
                ax.text(j, i, label, ha="center", va="center", fontsize=7,
                        fontweight="bold" if res.out else "normal")  # fmt: skip
                if res.out:
                    ax.add_patch(
                        Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, lw=1.6, ec="black")
                    )
        image = ax.imshow(data, cmap="RdYlGn_r", norm=norm, aspect="auto")
        ax.set_yticks(range(len(kinds)), kinds, fontsize=8)
        ax.set_xticks(range(len(cols)), [f"{p}\n{m.split('x')[0]}" for p, m in cols], fontsize=7)
        n_out = sum(r.out for r in rows)
        ax.set_title(
            f"{suite}: {n_out} of {len(rows)} cases out of bound "
            "(cell: worst error / bound; columns: phase, frame width px)",
            fontsize=9,
        )
    if image is not None:
        bar = fig.colorbar(image, ax=axes[:, 0].tolist(), shrink=0.6, pad=0.02)
        ticks = [0.25, 0.5, 1.0, 2.0, 4.0]
        bar.set_ticks(ticks, labels=[f"{t:g}" for t in ticks])
        bar.set_label("worst centre error / bound (log)", fontsize=8)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _parser() -> cli_args.ArgumentParser:
    p = cli_args.ArgumentParser(
        prog="python -m tests.vision_pi.accuracy_map",
        description="Measure the robustness suites' cases and draw worst error / bound "
        "per case (issue 14, item 1).",
    )
    p.add_argument(
        "suites", nargs="*", metavar="SUITE", help=f"of {', '.join(SUITES)} (default all)"
    )
    p.add_argument("--out", type=Path, help="write the figure (PNG) here")
    p.add_argument("--json", type=Path, help="also write the cases' errors (JSON) here")
    p.add_argument("--from", dest="source", type=Path, help="draw from a --json file, no measuring")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Measure (or read), print the summary, write the figure and the JSON asked for."""
    args = _parser().parse_args(argv)
    bad = [s for s in args.suites if s not in SUITES]
    if bad:
        print(f"error: unknown suite {bad[0]!r} (suites: {', '.join(SUITES)})", file=sys.stderr)
        return 2
    if args.source is not None and args.suites:
        print("error: --from draws a file's cases: give no SUITE with it", file=sys.stderr)
        return 2
    try:
        if args.source is not None:
            results = from_json(args.source.read_text())
        else:

            def show(r: CaseResult) -> None:
                flag = "MISS" if r.out else "ok"
                print(f"{r.suite:>8} {r.kind:>14} {r.phase:>8} {r.mode:>9} "
                      f"{r.worst:7.3f} / {r.bound:.1f} {flag}", flush=True)  # fmt: skip

            results = measure(args.suites or SUITES, show)
        if args.json is not None:
            args.json.write_text(to_json(results))
        if args.out is not None:
            draw(results, args.out)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print("\n".join(summary(results)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
