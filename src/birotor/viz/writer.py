"""The one video writer of :mod:`birotor.viz`: RGB frames to an MP4 or a GIF.

An MP4 is H.264 (``yuv420p``, ``+faststart``) from raw frames piped into the ``ffmpeg`` binary
that ``imageio-ffmpeg`` ships (:func:`ffmpeg_exe`; ``IMAGEIO_FFMPEG_EXE`` overrides it).  The
pipe is our own rather than ``imageio_ffmpeg.write_frames``, which neither captures ffmpeg's
messages nor checks its exit status: a failing ffmpeg here is a one-line :class:`RenderError`
with ffmpeg's last message.  A GIF is written by Pillow from palette frames held in memory.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import tempfile
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from birotor.config import ConfigError, file_label, shorten

FORMATS = ("mp4", "gif")


class RenderError(RuntimeError):
    """Writing an animation failed (ffmpeg failed, the disk filled up): one line."""

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))


def ffmpeg_exe() -> str:
    """The ffmpeg of ``imageio-ffmpeg``; a one-line :class:`~birotor.config.ConfigError` if none."""
    try:
        import imageio_ffmpeg

        exe = imageio_ffmpeg.get_ffmpeg_exe()
    except Exception as exc:  # noqa: BLE001 - imageio-ffmpeg raises RuntimeError, or is missing
        raise ConfigError(f"ffmpeg not found, cannot write an MP4 ({shorten(str(exc), 160)}); install "
                          "imageio-ffmpeg, or set IMAGEIO_FFMPEG_EXE, or write a GIF instead") from None
    if not exe or not os.path.isfile(exe) or not os.access(exe, os.X_OK):
        raise ConfigError(f"ffmpeg not found, cannot write an MP4: {shorten(exe)} is not an executable file")
    return exe


class Writer:
    """Writes ``(height, width, 3)`` uint8 frames to ``file`` (``name``: the file named in errors).

    Use as a context manager: leaving it normally finishes the file (raising :class:`RenderError`
    where ffmpeg failed); leaving it by an exception stops ffmpeg and drops the frames.
    """

    def __init__(self, file: Path, fmt: str, fps: float, size: tuple[int, int], name: Path,
                 exe: str | None = None) -> None:
        self.file, self.fps, self.name = file, fps, file_label(name)
        self.frames: list[Any] = []
        self.proc: subprocess.Popen[bytes] | None = None
        if fmt != "mp4":
            return
        w, h = size
        cmd = [exe or ffmpeg_exe(), "-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo",
               "-vcodec", "rawvideo", "-s", f"{w}x{h}", "-pix_fmt", "rgb24",
               "-r", str(Fraction(fps).limit_denominator(1001)), "-i", "-", "-an", "-vcodec", "h264",
               "-pix_fmt", "yuv420p", "-movflags", "+faststart", "-f", "mp4", str(file)]
        self.err = tempfile.TemporaryFile()
        try:
            self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                         stderr=self.err)
        except OSError as exc:
            self.err.close()
            raise RenderError(f"cannot start ffmpeg to write {self.name}: {exc.strerror or exc}") from None

    def write(self, rgb: np.ndarray) -> None:
        """Append a frame."""
        if self.proc is None:
            from PIL import Image

            self.frames.append(Image.fromarray(rgb).quantize(colors=255))
            return
        try:
            self.proc.stdin.write(np.ascontiguousarray(rgb, dtype=np.uint8).data)  # type: ignore[union-attr]
        except BrokenPipeError:
            self._finish()  # raises with ffmpeg's message
            raise RenderError(f"ffmpeg stopped while writing {self.name}") from None

    def _finish(self) -> None:
        if self.proc is None:
            self.frames[0].save(self.file, format="GIF", save_all=True, append_images=self.frames[1:],
                                duration=round(1000 / self.fps), loop=0)
            return
        try:
            with contextlib.suppress(BrokenPipeError):  # ffmpeg has gone: its exit status says why
                self.proc.stdin.close()  # type: ignore[union-attr]
            if code := self.proc.wait():
                self.err.seek(0)
                text = self.err.read().decode(errors="replace").strip()
                last = text.splitlines()[-1] if text else f"exit status {code}"
                raise RenderError(f"ffmpeg failed writing {self.name}: {last[:200]}")
        finally:
            self.err.close()

    def __enter__(self) -> Writer:
        return self

    def __exit__(self, kind: type[BaseException] | None, *rest: object) -> None:
        if kind is None:
            self._finish()
        elif self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            self.err.close()
