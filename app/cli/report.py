"""What the long commands (`run`, `turbo`, `imu`, `simulate`, `align`) show while they work and when
they end: a progress bar on stderr, and a summary on stdout.

The bar (rich's) is drawn only when stderr is a terminal and ``--quiet`` is not given, so logs, pipes
and ``2>file`` get no control characters. The summary is one JSON document with ``--json`` (always
printed), else a few lines of text (left out with ``--quiet``): what was written, the map's entropy
figures with their units, ESS and resamplings, estimated odometry parameters, wall time.
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any


def add_output_options(p, json_help: str = "print the summary as one JSON document on stdout") -> None:
    """``--json`` and ``--quiet``, the same on every command that computes something."""
    p.add_argument("--json", action="store_true", help=json_help)
    p.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="no progress bar and no text summary (errors and warnings still go to stderr)",
    )


def bar_wanted(args, stream=None) -> bool:
    """A progress bar only on a terminal, and not with --quiet."""
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty()) and not getattr(args, "quiet", False)


class Bar:
    """A progress bar of ``total`` units (steps, runs, stages); :meth:`update` sets how many are done
    and a short note (e.g. the ESS). Does nothing when not ``enabled``."""

    def __init__(self, enabled: bool, total: float, description: str, stream=None):
        self.enabled = enabled
        self._progress: Any = None
        self._task: Any = None
        self._total = float(total)
        self._description = description
        self._stream = sys.stderr if stream is None else stream

    def __enter__(self) -> Bar:
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            console = Console(file=self._stream, force_terminal=True)
            self._progress = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[note]}"),
                TimeElapsedColumn(),
                TextColumn("eta"),
                TimeRemainingColumn(),
                console=console,
                transient=False,
                refresh_per_second=8,
            )
            self._progress.start()
            self._task = self._progress.add_task(self._description, total=self._total, note="")
        return self

    def update(self, completed: float, note: str | None = None, description: str | None = None) -> None:
        if self._progress is None:
            return
        fields: dict[str, Any] = {"completed": completed}
        if note is not None:
            fields["note"] = note
        if description is not None:
            fields["description"] = description
        self._progress.update(self._task, **fields)

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None


class Clock:
    """Wall time since the command started its work, s."""

    def __init__(self) -> None:
        self.t0 = time.perf_counter()

    def seconds(self) -> float:
        return time.perf_counter() - self.t0


def map_figures(tmap, path: str | None = None) -> dict:
    """A map's hexagon count, map entropy (eq. 26) and step entropy rate (eq. 32) in bits, exactly
    as ``feetslam entropy --json`` gives them (None for an empty map, whose entropies are undefined)."""
    from app.engine import entropy

    doc: dict = {} if path is None else {"path": path}
    doc["hexes"] = int(tmap.n_hexes)
    if tmap.n_hexes == 0:
        doc["map_entropy_bits"] = doc["step_entropy_rate_bits"] = None
    else:
        doc["map_entropy_bits"] = float(entropy.map_entropy(tmap, "bits"))
        doc["step_entropy_rate_bits"] = float(entropy.step_entropy_rate(tmap, "bits"))
    return doc


def map_line(label: str, fig: dict) -> str:
    if fig["map_entropy_bits"] is None:
        return f"{label}: 0 hexagons (entropies undefined)"
    return (
        f"{label}: {fig['hexes']:,} hexagons, map entropy {fig['map_entropy_bits']:.4f} bits, "
        f"step entropy rate {fig['step_entropy_rate_bits']:.4f} bits"
    )


def written_line(written: list[dict]) -> str:
    if not written:
        return "wrote nothing (give an output option to keep the result)"
    return "wrote " + ", ".join(f"{w['path']} ({w['what']})" for w in written)


def emit(args, doc: dict, lines: list[str]) -> None:
    """The summary: ``doc`` as JSON with --json, else ``lines`` unless --quiet."""
    if getattr(args, "json", False):
        print(json.dumps(doc, indent=2, allow_nan=False))
    elif not getattr(args, "quiet", False):
        for line in lines:
            print(line)
