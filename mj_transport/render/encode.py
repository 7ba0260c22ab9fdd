"""H.264 encoding through imageio-ffmpeg, and joining the workers' segments into one mp4.

Each render worker encodes its own contiguous run of frames into a segment (so encoding overlaps
rendering and no frame crosses a process boundary); :func:`concat` then joins the segments with
ffmpeg's concat demuxer without re-encoding (every segment starts with a key frame and has the
same parameters), and moves the index to the front (``+faststart``).
"""

from __future__ import annotations

import subprocess
from collections.abc import Generator, Sequence
from pathlib import Path
from typing import Any

__all__ = ["concat", "encoder"]

PRESETS = {"fast": ("ultrafast", "23"), "high": ("medium", "18")}  # quality -> x264 preset, CRF


def encoder(
    path: Path, size: tuple[int, int], fps: int, quality: str, faststart: bool = True, threads: int = 0
) -> Generator[Any, Any, None]:
    """A primed imageio-ffmpeg writer of rgb24 frames of ``size`` (width, height) into ``path``.

    Send each frame as a C-contiguous (height, width, 3) uint8 array; ``close()`` finishes the file.
    ``threads``: encoder threads (0: ffmpeg's choice; 1 where each render worker has its own
    encoder: x264's frame threads would only fight over the same cores).
    """
    import imageio_ffmpeg

    preset, crf = PRESETS[quality]
    params = ["-preset", preset, "-crf", crf]
    if threads:
        params += ["-threads", str(threads)]
    if faststart:
        params += ["-movflags", "+faststart"]
    writer = imageio_ffmpeg.write_frames(
        str(path),
        size,
        fps=fps,
        codec="libx264",
        pix_fmt_in="rgb24",
        pix_fmt_out="yuv420p",
        quality=None,
        macro_block_size=2,
        ffmpeg_log_level="error",
        output_params=params,
    )
    writer.send(None)
    return writer


def concat(segments: Sequence[Path], path: Path) -> None:
    """Joins mp4 ``segments`` (same codec parameters) into ``path`` without re-encoding.

    Raises:
        RuntimeError: ffmpeg failed (its message is included).
    """
    import imageio_ffmpeg

    listing = Path(path).with_name(Path(path).name + ".segments.txt")
    listing.write_text("".join(f"file '{Path(s).resolve().as_posix()}'\n" for s in segments))
    cmd = [
        imageio_ffmpeg.get_ffmpeg_exe(),
        "-y",
        "-loglevel",
        "error",
        "-f",
        "concat",
        "-safe",
        "0",
        "-i",
        str(listing),
        "-c",
        "copy",
        "-movflags",
        "+faststart",
        str(path),
    ]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    finally:
        listing.unlink(missing_ok=True)
    if proc.returncode != 0:
        raise RuntimeError(f"ffmpeg could not join the video segments: {proc.stderr.strip()[-500:]}")
