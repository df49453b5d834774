"""Video files in and out through the ffmpeg binary that imageio-ffmpeg bundles (no system ffmpeg needed).

RGB: uint8 [T, H, W, 3]; depth: uint16 [T, H, W] (gray16le). Lossless codecs: FFV1 (depth and RGB, in .mkv),
H.264 at crf 0 in 4:4:4 (RGB; bit-exact in YUV, within a level or two in RGB). Decoding returns every frame; a
file that decodes to fewer frames than asked for is reported as truncated.
"""

import pathlib
import subprocess

import numpy as np

# pixel formats whose samples survive encoding unchanged with a lossless codec
LOSSLESS_CODECS = ("ffv1", "png", "rawvideo", "huffyuv", "ffvhuff")


def _ffmpeg() -> str:
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


DEPTH_PIX_FMTS = ("gray16le", "gray12le")  # 16-bit depth units, or 12-bit codes (LeRobot's quantised depth)


def _encoder_args(depth: bool, codec: str, depth_pix_fmt: str = "gray16le") -> list[str]:
    if depth and depth_pix_fmt not in DEPTH_PIX_FMTS:
        raise ValueError(f"depth_pix_fmt must be one of {DEPTH_PIX_FMTS}, got {depth_pix_fmt!r}")
    if codec == "ffv1":
        return ["-c:v", "ffv1", "-level", "3", "-pix_fmt", depth_pix_fmt if depth else "bgr0"]
    if codec == "h264" and not depth:
        return ["-c:v", "libx264", "-crf", "0", "-preset", "veryfast", "-pix_fmt", "yuv444p"]
    if codec == "hevc" and depth and depth_pix_fmt == "gray12le":  # LeRobot's depth encoding: HEVC Main 12 lossless
        # without B-frames: with them, 12-bit 4:0:0 frames came back with a few codes changed (x265 4.3, ffmpeg 9.0)
        return ["-c:v", "libx265", "-pix_fmt", "gray12le", "-x265-params", "lossless=1:bframes=0:log-level=error"]
    raise ValueError(
        f"codec must be 'ffv1' (depth or RGB), 'h264' (RGB) or 'hevc' (12-bit depth), got {codec!r} for "
        f"{'depth' if depth else 'RGB'}"
    )


class VideoWriter:
    """Streams frames into one video file (many episodes one after another): `write(frames)` any number of
    times, then `close()`. depth: uint16 [T, H, W] frames (stored as `depth_pix_fmt`: gray16le, or gray12le for
    12-bit codes 0..4095), else uint8 [T, H, W, 3] RGB."""

    def __init__(self, path: str | pathlib.Path, size: tuple[int, int], fps: float, *, depth: bool,
                 codec: str = "ffv1", depth_pix_fmt: str = "gray16le") -> None:  # fmt: skip
        self.path, self.size, self.depth, self.frames = pathlib.Path(path), tuple(size), depth, 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        h, w = size
        cmd = [_ffmpeg(), "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", depth_pix_fmt if depth else "rgb24",
               "-s", f"{w}x{h}", "-r", f"{fps}", "-i", "-", *_encoder_args(depth, codec, depth_pix_fmt), "-r", f"{fps}",
               str(self.path)]  # fmt: skip
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)

    def write(self, frames: np.ndarray) -> None:
        frames = np.ascontiguousarray(frames)
        shape = (*self.size,) if self.depth else (*self.size, 3)
        dtype = np.uint16 if self.depth else np.uint8
        if frames.dtype != dtype or frames.shape[1:] != shape:
            raise ValueError(f"{self.path}: frames must be {np.dtype(dtype)} [T, {', '.join(map(str, shape))}], "
                             f"got {frames.dtype} {frames.shape}")  # fmt: skip
        self._proc.stdin.write(frames.astype(frames.dtype.newbyteorder("<"), copy=False).tobytes())
        self.frames += len(frames)

    def close(self) -> None:
        self._proc.stdin.close()
        err = self._proc.stderr.read().decode(errors="replace")
        if self._proc.wait():
            raise RuntimeError(f"ffmpeg could not write {self.path}: {err[-500:]}")


def encode(path: str | pathlib.Path, frames: np.ndarray, fps: float, *, codec: str = "ffv1") -> pathlib.Path:
    """Writes frames (uint8 [T, H, W, 3] RGB or uint16 [T, H, W] depth) to `path`. codec: "ffv1" (lossless, both
    kinds) or "h264" (RGB only; crf 0 in 4:4:4: exact in YUV, within a few levels in RGB)."""
    frames = np.asarray(frames)
    depth = frames.dtype == np.uint16
    writer = VideoWriter(path, frames.shape[1:3], fps, depth=depth, codec=codec)
    writer.write(frames)
    writer.close()
    return writer.path


def decode(path: str | pathlib.Path, *, depth: bool, size: tuple[int, int], first: int = 0,
           count: int | None = None, depth_pix_fmt: str = "gray16le") -> np.ndarray:  # fmt: skip
    """Frames first .. first + count - 1 of a video (all from `first` when count is None): uint16 [N, H, W] for
    depth, uint8 [N, H, W, 3] for RGB; size = (H, W) as the dataset declares it. depth_pix_fmt: "gray12le" reads
    a 12-bit stream's codes (0..4095) unscaled; "gray16le" a 16-bit one's values."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"video {path} is missing")
    h, w = size
    if depth and depth_pix_fmt not in DEPTH_PIX_FMTS:
        raise ValueError(f"depth_pix_fmt must be one of {DEPTH_PIX_FMTS}, got {depth_pix_fmt!r}")
    pix, channels, dtype = (depth_pix_fmt, 1, np.uint16) if depth else ("rgb24", 3, np.uint8)
    select = f"select=gte(n\\,{first})" + (f"*lt(n\\,{first + count})" if count is not None else "")
    cmd = [_ffmpeg(), "-loglevel", "error", "-i", str(path), "-vf", select, "-fps_mode", "passthrough",
           "-f", "rawvideo", "-pix_fmt", pix, "-"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, check=False)
    if proc.returncode:
        raise ValueError(
            f"{path} could not be decoded (truncated or corrupt?): {proc.stderr.decode(errors='replace')[-300:]}"
        )
    frame_bytes = h * w * channels * np.dtype(dtype).itemsize
    data = proc.stdout
    if len(data) % frame_bytes:
        raise ValueError(f"{path}: decoded {len(data)} bytes, not a whole number of {w}x{h} frames; wrong size?")
    frames = np.frombuffer(data, np.dtype(dtype).newbyteorder("<")).astype(dtype)
    frames = frames.reshape(-1, h, w) if depth else frames.reshape(-1, h, w, 3)
    if count is not None and len(frames) != count:
        raise ValueError(f"{path}: asked for frames {first}..{first + count - 1}, the file holds only "
                         f"{first + len(frames)}: the video is truncated")  # fmt: skip
    return frames
