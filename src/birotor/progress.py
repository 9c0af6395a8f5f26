"""The progress bar of the long commands (``montecarlo``, ``tune``, ``reproduce``, ``validate``).

One line on stderr::

    [#########---------------------] 3/10 runs   12.4 s  <what is happening>

On a terminal the line is redrawn in place (``\\r``) and ended by :meth:`Progress.close`; when
stderr is not a terminal (a file, a pipe, a CI log) each update is a line of its own, or only
every ``every``-th one (and the first and the last), so that a log stays short.  Disabled
(``--quiet``) it writes nothing.  As a context manager it closes itself, also on an error.
Importing this imports nothing heavy.
"""

from __future__ import annotations

import shutil
import sys
import time
from typing import Any, TextIO

#: Characters of the bar between the brackets.
WIDTH = 30


class Progress:
    """A progress bar on ``stream`` (stderr) over ``total`` steps.

    ``unit`` follows the count (``" runs"``); ``every`` thins the lines written when the stream
    is not a terminal.  :meth:`update` sets the count, :meth:`advance` adds one, :meth:`step`
    says what is being done without counting it.
    """

    def __init__(self, total: int, enabled: bool = True, *, unit: str = "", every: int = 1,
                 stream: TextIO | None = None) -> None:
        self.total, self.done, self.unit, self.every = total, 0, unit, max(1, every)
        self.enabled = enabled
        self.stream = sys.stderr if stream is None else stream
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self._width = 0  # of the line on the terminal, to blank what a shorter one leaves

    @property
    def elapsed(self) -> float:
        """Seconds since the bar was made."""
        return time.perf_counter() - self.t0

    def line(self, detail: str = "") -> str:
        """The bar as it stands, with ``detail`` after the count and the time."""
        fill = min(WIDTH, int(WIDTH * self.done / max(self.total, 1)))
        bar = "#" * fill + "-" * (WIDTH - fill)
        text = f"[{bar}] {self.done}/{self.total}{self.unit}  {self.elapsed:6.1f} s"
        return f"{text}  {detail}" if detail else text

    def update(self, done: int, detail: str = "", total: int | None = None) -> None:
        """``done`` steps of ``total`` (unchanged if ``None``) are done; ``detail`` says more."""
        self.done = done
        if total is not None:
            self.total = total
        if not self.enabled:
            return
        if not self.tty and done % self.every and done not in (1, self.total):
            return
        self._write(self.line(detail))

    def step(self, label: str) -> None:
        """Show ``label`` (what is being done now) without counting a step."""
        if self.enabled:
            self._write(self.line(label))

    def advance(self, label: str = "") -> None:
        """One more step is done (``label``: which)."""
        self.update(self.done + 1, label)

    def close(self) -> None:
        """End the terminal's line (the bar stays on it)."""
        if self.enabled and self.tty and self._width:
            self.stream.write("\n")
            self.stream.flush()
            self._width = 0

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _write(self, msg: str) -> None:
        if self.tty:  # one line of the terminal: a longer one would wrap, and \r redraw only its end
            msg = msg[: shutil.get_terminal_size((120, 24)).columns - 1]
            self.stream.write("\r" + msg.ljust(self._width))
            self._width = len(msg)
        else:
            self.stream.write(msg + "\n")
        self.stream.flush()


__all__ = ["WIDTH", "Progress"]
