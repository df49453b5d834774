"""Progress output that suits both a terminal and a log file.

On a terminal, a tqdm bar redraws in place. Redirected to a file (CI, `nohup`, a batch job), every redraw
would be kept as one endless line, so there the bar is off and the caller logs one plain line per interval
(`bar.interactive` tells which).
"""

import sys

import tqdm


def bar(iterable=None, *, desc: str, total: int | None = None, initial: int = 0, enabled: bool = True) -> tqdm.tqdm:
    """A tqdm bar when stderr is a terminal and `enabled`; otherwise a silent one. `bar.interactive` is True
    when it draws."""
    interactive = enabled and sys.stderr.isatty()
    progress = tqdm.tqdm(iterable, desc=desc, total=total, initial=initial, disable=not interactive,
                         dynamic_ncols=True)  # fmt: skip
    progress.interactive = interactive
    return progress
