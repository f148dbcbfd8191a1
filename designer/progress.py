"""Progress display for long symbolic runs (tqdm on stderr)."""

from __future__ import annotations

import contextlib
import sys
from typing import Callable, Iterator

from tqdm.auto import tqdm

STAGES = (
    "Lie brackets",
    "privileged coordinates",
    "homogeneous approximation",
    "homogeneity parameters",
    "residual",
    "stage cost",
)


@contextlib.contextmanager
def stage_progress(disable: bool = False, stages=STAGES) -> Iterator[Callable[[str], None]]:
    """Yield a ``step(stage_name)`` callback that advances a tqdm bar."""
    bar = tqdm(total=len(stages), desc="analysis", unit="stage", file=sys.stderr, disable=disable, leave=False)
    seen: list[str] = []

    def step(name: str) -> None:
        if seen:
            bar.update(1)
        seen.append(name)
        bar.set_postfix_str(name)

    step.enabled = not disable  # stages with bars of their own (the certificate) follow it
    try:
        yield step
        bar.update(bar.total - bar.n)
    finally:
        bar.close()
