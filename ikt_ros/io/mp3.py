"""MP3 byte stream -> float frames: audio_common's ``audio_capture`` publishes MP3 by default.

``audio_capture`` (audio_common, ``ros2`` branch, ``audio_capture_node.cpp``) encodes with
GStreamer's ``lamemp3enc`` unless started with ``format:=wave`` and publishes each encoder buffer
as one ``AudioData`` message; ``AudioInfo.coding_format`` is then ``mp3``. Many recorded bags
carry that audio with no AudioInfo at all, so MP3 is also recognised by its bytes
(:func:`looks_like_mp3`: an ID3v2 tag, or MPEG audio frame headers that chain).

:class:`Mp3Decoder` decodes in streaming fashion. It cuts the byte stream into MPEG audio frames
(a frame may straddle messages, messages may hold several frames), and decodes each batch of
complete frames with libsndfile (through ``soundfile``; MP3 needs libsndfile >= 1.1, which the
``soundfile`` wheels bundle). Layer III frames borrow bits from earlier frames (the bit
reservoir, at most 511 bytes back) and the synthesis filter bank carries state across frames,
so every batch is decoded after ``context_bytes`` of the frames before it (at least two frames)
and their output is discarded: the samples are then those of decoding the whole stream at once
(checked in test/test_mp3.py). A Xing / Info header frame (written by encoders at the start of
a file) carries no audio and is skipped.

Timestamps: the first frame that begins in a message gets that message's stamp; later frames
continue from it at the frame's sample rate (unstamped data: continuous from 0). A decoded
sample comes out ``delay_samples`` after the input sample it encodes (LAME's 576-sample encoder
delay plus the decoder's 529, :data:`LAME_DELAY_SAMPLES`); decoded blocks are stamped that much
earlier, so that the samples keep the times of the audio they encode when a message's stamp is
that of its first frame's input (as in test/test_mp3.py). Measured there: audio features of a
160 kbit/s 16 kHz tone differ from the PCM path's by about 1 dB on average.
"""

from __future__ import annotations

import io
from collections import deque
from dataclasses import dataclass

import numpy as np

from ikt_ros.errors import MessageError
from ikt_ros.records import AudioFormat, AudioFrames, F32Array

__all__ = [
    "LAME_DELAY_SAMPLES",
    "MP3_CODINGS",
    "FrameHeader",
    "Mp3Decoder",
    "find_sync",
    "is_mp3_coding",
    "looks_like_mp3",
    "mp3_unavailable",
    "parse_header",
]

MP3_CODINGS = frozenset({"mp3", "mpeg", "mpga", "audio/mpeg", "audio/mp3", "audio/x-mp3"})
"""``coding_format`` values taken as MPEG audio (compared case-insensitively)."""

WAVE_HINT = ("or record PCM: ros2 launch audio_capture capture.launch.py format:=wave "
             "(AudioInfo coding_format 'wave')")

_BITRATES_KBPS = {
    # (MPEG-1, layer) and (MPEG-2/2.5, layer); index 0 is "free", 15 invalid.
    (1, 1): (0, 32, 64, 96, 128, 160, 192, 224, 256, 288, 320, 352, 384, 416, 448),
    (1, 2): (0, 32, 48, 56, 64, 80, 96, 112, 128, 160, 192, 224, 256, 320, 384),
    (1, 3): (0, 32, 40, 48, 56, 64, 80, 96, 112, 128, 160, 192, 224, 256, 320),
    (2, 1): (0, 32, 48, 56, 64, 80, 96, 112, 128, 144, 160, 176, 192, 224, 256),
    (2, 2): (0, 8, 16, 24, 32, 40, 48, 56, 64, 80, 96, 112, 128, 144, 160),
    (2, 3): (0, 8, 16, 24, 32, 40, 48, 56, 64, 80, 96, 112, 128, 144, 160),
}
_RATES_HZ = {3: (44100, 48000, 32000), 2: (22050, 24000, 16000), 0: (11025, 12000, 8000)}
"""Sample rates by the header's version bits: 3 MPEG-1, 2 MPEG-2, 0 MPEG-2.5."""

LAME_DELAY_SAMPLES = 576 + 529
"""Input-to-output delay of a LAME-encoded stream through mpg123 (encoder + decoder)."""

MIN_DECODE_FRAMES = 3
"""Frames (context included) libsndfile is given at least: it refuses a one-frame stream."""

MAX_UNSYNCED_BYTES = 4096
"""Bytes without two chained frame headers after which a stream is not MPEG audio (the longest
MPEG audio frame is 1728 bytes)."""


@dataclass(frozen=True)
class FrameHeader:
    """One MPEG audio frame header: ``length`` bytes in all, ``samples`` per channel."""

    version: int
    layer: int
    rate_hz: int
    channels: int
    bitrate_kbps: int
    length: int
    samples: int


def parse_header(data: bytes | bytearray, offset: int = 0) -> FrameHeader | None:
    """The frame header at ``offset`` (4 bytes), or None when there is none (or it is invalid)."""
    if offset < 0 or len(data) < offset + 4:
        return None
    b0, b1, b2, b3 = data[offset], data[offset + 1], data[offset + 2], data[offset + 3]
    if b0 != 0xFF or (b1 & 0xE0) != 0xE0:
        return None
    version_bits = (b1 >> 3) & 3
    layer = 4 - ((b1 >> 1) & 3)
    bitrate_index = b2 >> 4
    rate_index = (b2 >> 2) & 3
    if version_bits == 1 or layer == 4 or bitrate_index in (0, 15) or rate_index == 3:
        return None  # reserved values, or "free" bitrate (no frame length in the header)
    version = 1 if version_bits == 3 else 2
    rate = _RATES_HZ[version_bits][rate_index]
    bitrate = _BITRATES_KBPS[(version, layer)][bitrate_index]
    padding = (b2 >> 1) & 1
    if layer == 1:
        samples = 384
        length = (12 * bitrate * 1000 // rate + padding) * 4
    else:
        samples = 576 if (layer == 3 and version == 2) else 1152
        length = samples // 8 * bitrate * 1000 // rate + padding
    channels = 1 if (b3 >> 6) == 3 else 2
    return FrameHeader(version=version, layer=layer, rate_hz=rate, channels=channels,
                       bitrate_kbps=bitrate, length=length, samples=samples)


def _same_stream(a: FrameHeader, b: FrameHeader) -> bool:
    return (a.version, a.layer, a.rate_hz, a.channels) == (b.version, b.layer, b.rate_hz,
                                                           b.channels)


def find_sync(data: bytes | bytearray, start: int = 0) -> int | None:
    """The offset of the first frame header confirmed by the header right after its frame.

    A header whose frame ends exactly at the end of ``data`` (a message holding whole frames,
    as ``audio_capture`` sends them) counts as confirmed too.
    """
    i = data.find(b"\xff", start)
    while 0 <= i <= len(data) - 4:
        head = parse_header(data, i)
        if head is not None:
            end = i + head.length
            if end == len(data):
                return i
            after = parse_header(data, end)
            if after is not None and _same_stream(head, after):
                return i
        i = data.find(b"\xff", i + 1)
    return None


def _id3_length(data: bytes | bytearray) -> int | None:
    """Length of an ID3v2 tag at the start of ``data`` (None: no tag or not enough bytes)."""
    if len(data) < 10 or data[:3] != b"ID3":
        return None
    size = 0
    for byte in data[6:10]:
        size = (size << 7) | (byte & 0x7F)
    footer = 10 if data[5] & 0x10 else 0
    return 10 + size + footer


def looks_like_mp3(data: bytes | bytearray) -> bool:
    """Whether ``data`` (the first audio message of a stream) is MPEG audio, not PCM.

    True for an ID3v2 tag or a frame header at the start that :func:`find_sync` confirms. PCM
    practically never passes: 16-bit samples would have to spell a Layer I-III header with a
    valid bitrate and sample rate exactly where the next header must start.
    """
    if data[:3] == b"ID3":
        return True
    return find_sync(data[:MAX_UNSYNCED_BYTES]) == 0


def is_mp3_coding(coding_format: str) -> bool:
    """Whether an AudioInfo ``coding_format`` names MPEG audio (``mp3``, ``audio/mpeg``...)."""
    return coding_format.strip().lower() in MP3_CODINGS


def mp3_unavailable() -> str | None:
    """Why MP3 cannot be decoded here, or None when libsndfile (via soundfile) can."""
    try:
        import soundfile
    except (ImportError, OSError) as err:  # OSError: libsndfile itself missing
        return f"the soundfile package cannot be loaded ({err})"
    if "MP3" not in soundfile.available_formats():
        return (f"libsndfile {soundfile.__libsndfile_version__} was built without MP3 "
                "(needs libsndfile >= 1.1 with mpg123)")
    return None


def _is_info_frame(frame: bytes) -> bool:
    """A Xing / Info / VBRI header frame (no audio) as encoders write first in a file."""
    return any(tag in frame[4:64] for tag in (b"Xing", b"Info", b"VBRI"))


def _side_info_bytes(head: FrameHeader) -> int:
    """Layer III side information length: where a Xing tag starts after the header."""
    if head.version == 1:
        return 17 if head.channels == 1 else 32
    return 9 if head.channels == 1 else 17


def main_data_begin(frame: bytes | bytearray, head: FrameHeader) -> int:
    """How many bytes before this Layer III frame its audio data begins (the bit reservoir)."""
    at = 4 if frame[1] & 1 else 6  # protection bit clear: a 16-bit CRC follows the header
    if len(frame) < at + 2:
        return 0
    if head.version == 1:
        return (frame[at] << 1) | (frame[at + 1] >> 7)  # 9 bits
    return frame[at]  # 8 bits


def xing_frame(first: bytes, head: FrameHeader, frames: int) -> bytes:
    """A Xing header frame saying the stream that follows has ``frames`` frames.

    libsndfile takes the length of an MP3 stream without one from the file size and the first
    frame's bitrate, which is wrong for VBR/ABR audio (``lamemp3enc`` without ``cbr``), and
    stops reading there; with the frame count it reads every frame. (mpg123 then also drops its
    529-sample decoder delay at the front, which the context frames absorb.)
    """
    out = bytearray(head.length)
    out[:4] = first[:4]
    out[1] |= 1  # no CRC: the side information starts right after the header
    at = 4 + _side_info_bytes(head)
    out[at:at + 12] = b"Xing" + (1).to_bytes(4, "big") + frames.to_bytes(4, "big")
    return bytes(out)


def _clean_start(context: list[bytes]) -> int:
    """Where to start decoding the context: the latest frame with two after it that needs no
    bit reservoir (then the decoder has every bit it asks for), else the oldest.

    A first frame that lacks its reservoir decodes to garbage (discarded with the rest of the
    context's output) and makes mpg123 print ``part2_3_length ... too large`` on stderr; with
    VBR/ABR streams whose reservoir never empties that can happen every few batches, the
    samples returned are unaffected (test/test_mp3.py).
    """
    for i in range(len(context) - 3, -1, -1):
        head = parse_header(context[i])
        if head is not None and head.layer == 3 and main_data_begin(context[i], head) == 0:
            return i
    return 0


class Mp3Decoder:
    """Stateful decoder of one MPEG audio stream (see the module docstring).

    Same interface as :class:`~ikt_ros.io.audio.PcmDecoder`: ``decode(data, t_ns)`` returns
    :class:`AudioFrames` (``(n, channels)`` float32) or None when no frame completed.

    :param fmt: the stream's AudioInfo, if any (the frame headers decide rate and channels).
    :param context_bytes: bytes of earlier frames decoded (and discarded) before each batch.
    :param delay_samples: the codec delay taken off the stamps (see the module docstring).
    """

    def __init__(self, fmt: AudioFormat | None = None, *, context_bytes: int = 2048,
                 delay_samples: int = LAME_DELAY_SAMPLES) -> None:
        reason = mp3_unavailable()
        if reason is not None:
            raise MessageError(f"MP3 audio cannot be decoded: {reason}; install soundfile "
                               f">= 0.12 {WAVE_HINT}")
        self.format = fmt
        self.context_bytes = int(context_bytes)
        self.delay_samples = int(delay_samples)
        self.frames_out = 0
        """Sample frames decoded so far."""
        self.mpeg_frames = 0
        """MPEG frames decoded so far."""
        self.skipped_bytes = 0
        """Bytes that were not part of a frame (before the first header, after damage)."""
        self.reset()

    def reset(self) -> None:
        """Forget the stream (e.g. after a clock jump); the next bytes must sync again."""
        self._buf = bytearray()
        self._base = 0  # stream offset of _buf[0]
        self._chunks: deque[tuple[int, int | None]] = deque()  # (stream offset, stamp)
        self._context: deque[bytes] = deque()
        self._waiting: list[tuple[bytes, FrameHeader, int]] = []  # too few frames to decode yet
        self._synced = False
        self._not_mpeg = False  # MAX_UNSYNCED_BYTES passed without a frame
        self._started = False  # past a possible ID3v2 tag at the start
        self._id3_left = 0
        self._last_frame_t: int | None = None
        self._last_frame_at = -1
        self._prev_samples, self._prev_rate = 0, 1
        self._last_head: FrameHeader | None = None

    @property
    def pending_bytes(self) -> int:
        """Bytes of an incomplete frame (or not yet synced) carried to the next chunk."""
        return len(self._buf)

    def set_format(self, fmt: AudioFormat) -> None:
        """A new AudioInfo: kept for reference; the frame headers decide the format."""
        self.format = fmt

    # -- framing -----------------------------------------------------------------------------

    def _skip(self, n: int) -> None:
        del self._buf[:n]
        self._base += n

    def _take_frames(self) -> list[tuple[bytes, FrameHeader, int]]:
        """Complete frames at the front of the buffer: (bytes, header, stream offset)."""
        out: list[tuple[bytes, FrameHeader, int]] = []
        if not self._started:
            tag = _id3_length(self._buf)
            if tag is None and len(self._buf) < 10 and self._buf[:3] == b"ID3"[:len(self._buf)]:
                return out  # maybe an ID3 tag; wait for its header
            self._started = True
            if tag is not None:
                self._id3_left = tag
        if self._id3_left > 0:
            n = min(self._id3_left, len(self._buf))
            self._skip(n)
            self._id3_left -= n
            if self._id3_left > 0:
                return out
        while True:
            if not self._synced:
                at = find_sync(self._buf)
                if at is None:
                    if len(self._buf) > MAX_UNSYNCED_BYTES or (self._not_mpeg
                                                                and len(self._buf) > 3):
                        drop = len(self._buf) - 3
                        self.skipped_bytes += drop
                        self._skip(drop)
                        self._not_mpeg = True  # from now on each such message fails at once
                        raise MessageError(
                            f"{drop} bytes of audio hold no MPEG audio frame: not MP3 although "
                            "the AudioInfo says so (PCM? then its coding_format must be 'wave')")
                    return out
                self.skipped_bytes += at
                self._skip(at)
                self._synced = True
                self._not_mpeg = False
            head = parse_header(self._buf)
            if head is None:
                if len(self._buf) < 4:
                    return out
                self._synced = False  # damage: search again
                self._context.clear()
                self._skip(1)
                self.skipped_bytes += 1
                continue
            if len(self._buf) < head.length:
                return out
            frame = bytes(self._buf[:head.length])
            offset = self._base
            self._skip(head.length)
            if self._last_head is None and _is_info_frame(frame):
                self._last_head = head
                continue
            self._last_head = head
            out.append((frame, head, offset))

    def _stamp(self, offset: int, head: FrameHeader) -> int:
        """The time of a frame starting at stream ``offset`` (see the module docstring)."""
        while len(self._chunks) > 1 and self._chunks[1][0] <= offset:
            self._chunks.popleft()
        chunk_at, chunk_t = self._chunks[0] if self._chunks else (0, None)
        if chunk_t is not None and self._last_frame_at < chunk_at <= offset:
            t = chunk_t  # the first frame that begins in this chunk
        elif self._last_frame_t is not None:
            t = self._last_frame_t + round(self._prev_samples * 1e9 / self._prev_rate)
        else:
            t = chunk_t or 0
        self._last_frame_at = offset
        self._last_frame_t = t
        self._prev_samples, self._prev_rate = head.samples, head.rate_hz
        return t

    # -- decoding ----------------------------------------------------------------------------

    def decode(self, data: bytes | memoryview, t_ns: int | None = None) -> AudioFrames | None:
        """Decode one chunk whose first byte arrived stamped ``t_ns`` (int ns; None: unknown)."""
        self._chunks.append((self._base + len(self._buf), t_ns))
        self._buf += bytes(data)
        frames = self._waiting + self._take_frames()
        if not frames:
            return None
        first = frames[0][1]
        cut = next((i for i, f in enumerate(frames) if not _same_stream(f[1], first)),
                   len(frames))
        frames, rest = frames[:cut], frames[cut:]
        if len(frames) + len(self._context) < MIN_DECODE_FRAMES:
            if rest:  # too short a stretch of the old format to decode: given up
                self.skipped_bytes += sum(len(f[0]) for f in frames)
                self._context.clear()
            self._waiting = rest or frames  # libsndfile does not open a one-frame stream
            return None
        self._waiting = rest
        head = frames[0][1]
        start_t = self._stamp(frames[0][2], head)
        for _, h, offset in frames[1:]:
            self._stamp(offset, h)
        samples = self._decode_batch([f[0] for f in frames], sum(f[1].samples for f in frames),
                                     head.channels)
        if rest:
            self._context.clear()  # the next batch starts a new format
        self.mpeg_frames += len(frames)
        self.frames_out += samples.shape[0]
        start_t -= round(self.delay_samples * 1e9 / head.rate_hz)
        return AudioFrames(t_ns=start_t, samples=samples, rate_hz=head.rate_hz)

    def _decode_batch(self, frames: list[bytes], n: int, channels: int) -> F32Array:
        import soundfile

        context = list(self._context)
        parts = context[_clean_start(context):] + frames
        head = parse_header(parts[0])
        if head is not None and head.layer == 3:
            parts.insert(0, xing_frame(parts[0], head, len(parts)))
        blob = b"".join(parts)
        try:
            decoded, _ = soundfile.read(io.BytesIO(blob), dtype="float32", always_2d=True)
        except RuntimeError as err:  # soundfile.LibsndfileError is one
            raise MessageError(f"MP3 data could not be decoded ({err}); {WAVE_HINT}") from err
        out = np.asarray(decoded, dtype=np.float32)
        if out.shape[1] != channels:
            out = out[:, :1] if channels == 1 else np.repeat(out[:, :1], channels, axis=1)
        if out.shape[0] >= n:
            tail: F32Array = np.ascontiguousarray(out[out.shape[0] - n:])
        else:  # the decoder gave fewer samples than the headers promise: pad the front
            tail = np.concatenate([np.zeros((n - out.shape[0], channels), np.float32), out])
        for frame in frames:  # keep enough of the stream for the next batch's reservoir
            self._context.append(frame)
        while (len(self._context) > 2
               and sum(map(len, self._context)) - len(self._context[0]) >= self.context_bytes):
            self._context.popleft()
        return tail
