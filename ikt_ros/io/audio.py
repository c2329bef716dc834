"""PCM byte stream -> float frames, for ``audio_common_msgs`` audio.

``audio_capture`` publishes ``AudioInfo`` once (latched) and then ``AudioData`` /
``AudioDataStamped`` chunks of interleaved PCM bytes whose boundaries need not fall on a sample,
let alone a frame (one sample per channel). :class:`PcmDecoder` keeps the incomplete tail of each
chunk and prepends it to the next, so any split of a byte stream decodes to the same samples::

    decoder = PcmDecoder(audio_format_from_msg(info_msg))     # or PcmDecoder(AudioFormat(...))
    for m in audio_msgs:
        t_ns, data = audio_payload(m)                         # ikt_ros.io.convert
        frames = decoder.decode(data, t_ns)                   # AudioFrames | None
    mono = to_mono(frames.samples)                            # (n,) float32

Sample formats (GStreamer names, as used by audio_common): ``S16LE`` (the default when
``sample_format`` is empty), ``S16BE``, ``S24LE``, ``S24BE`` (packed 3 bytes), ``S24_32LE``
(24 bit in 4 bytes), ``S32LE``, ``S32BE``, ``U8``, ``S8``, ``F32LE``, ``F32BE``, ``F64LE``;
the aliases ``S16``/``S24``/``S32``/``F32``/``F64`` mean little-endian. Integers are scaled by
``2**(bits-1)`` into [-1, 1); floats are clipped to [-1, 1], NaN/Inf become 0.
``coding_format`` must be PCM (``wave``, ``pcm``, ``raw``, ``audio/x-raw`` or empty) for
:class:`PcmDecoder`; :func:`decoder_for` picks :class:`~ikt_ros.io.mp3.Mp3Decoder` for MP3 (the
default of audio_common's ``audio_capture``) and :func:`sniff_decoder` recognises MP3 by its
bytes when no AudioInfo exists. Other compressed audio raises :class:`MessageError` saying how
to record PCM; features are never computed from compressed bytes.

Timestamps: a chunk's stamp is taken as the time of its first byte. The first frame of a decoded
block may have begun in the previous chunk (a carried partial frame of ``p`` bytes); its time is
then ``stamp - (p / frame_bytes) / rate`` seconds. For unstamped ``AudioData`` (``t_ns=None``) the
time continues from the previous block (0 at the start of the stream).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from ikt_ros.errors import MessageError
from ikt_ros.records import AudioFormat, AudioFrames, F32Array

PCM_CODINGS = frozenset({"", "wave", "wav", "pcm", "raw", "audio/x-raw"})
"""``coding_format`` values accepted as uncompressed PCM (compared case-insensitively)."""

RECORD_PCM_HINT = (
    "record uncompressed PCM instead: ros2 launch audio_capture capture.launch.py format:=wave "
    "(AudioInfo coding_format 'wave' or PCM, sample_format S16LE)"
)


@dataclass(frozen=True)
class SampleFormat:
    """How one sample is stored: ``width`` bytes, numpy ``dtype`` (None: packed 24 bit), scale."""

    name: str
    width: int
    dtype: str | None
    scale: float
    offset: float = 0.0
    big_endian: bool = False

    @property
    def is_float(self) -> bool:
        """True for IEEE float samples (F32*, F64*)."""
        return self.dtype is not None and "f" in self.dtype


SAMPLE_FORMATS: dict[str, SampleFormat] = {
    f.name: f
    for f in (
        SampleFormat("U8", 1, "u1", 128.0, offset=128.0),
        SampleFormat("S8", 1, "i1", 128.0),
        SampleFormat("S16LE", 2, "<i2", 32768.0),
        SampleFormat("S16BE", 2, ">i2", 32768.0),
        SampleFormat("S24LE", 3, None, 8388608.0),
        SampleFormat("S24BE", 3, None, 8388608.0, big_endian=True),
        SampleFormat("S24_32LE", 4, "<i4", 8388608.0),
        SampleFormat("S32LE", 4, "<i4", 2147483648.0),
        SampleFormat("S32BE", 4, ">i4", 2147483648.0),
        SampleFormat("F32LE", 4, "<f4", 1.0),
        SampleFormat("F32BE", 4, ">f4", 1.0),
        SampleFormat("F64LE", 8, "<f8", 1.0),
    )
}
"""Supported sample formats by GStreamer name."""

_ALIASES = {"": "S16LE", "S16": "S16LE", "S24": "S24LE", "S32": "S32LE", "F32": "F32LE",
            "F64": "F64LE"}


def sample_format(name: str) -> SampleFormat:
    """Look up ``name`` (case-insensitive, aliases allowed); :class:`MessageError` if unknown."""
    key = name.strip().upper()
    key = _ALIASES.get(key, key)
    try:
        return SAMPLE_FORMATS[key]
    except KeyError:
        raise MessageError(
            f"AudioInfo.sample_format: {name!r} is not supported (expected one of "
            f"{', '.join(SAMPLE_FORMATS)}); {RECORD_PCM_HINT}"
        ) from None


def check_format(fmt: AudioFormat) -> SampleFormat:
    """Validate ``fmt`` for PCM decoding and return its sample format."""
    coding = fmt.coding_format.strip().lower()
    if coding not in PCM_CODINGS:
        raise MessageError(
            f"AudioInfo.coding_format: {fmt.coding_format!r} audio cannot be decoded (only "
            f"uncompressed PCM); {RECORD_PCM_HINT}"
        )
    if fmt.channels < 1:
        raise MessageError(f"AudioInfo.channels: expected >= 1, got {fmt.channels}")
    if fmt.rate_hz < 1:
        raise MessageError(f"AudioInfo.sample_rate: expected > 0 Hz, got {fmt.rate_hz}")
    return sample_format(fmt.sample_format)


def decode_pcm(data: bytes | memoryview, spec: SampleFormat, channels: int) -> F32Array:
    """Whole frames of interleaved PCM ``data`` -> ``(n, channels)`` float32 in [-1, 1].

    ``len(data)`` must be a multiple of ``spec.width * channels``.
    """
    frame = spec.width * channels
    if len(data) % frame:
        raise MessageError(f"PCM data of {len(data)} bytes is not a whole number of "
                           f"{frame}-byte frames")
    if spec.is_float:  # Clip in the stored precision, so F64 values cannot overflow float32.
        stored = np.frombuffer(data, dtype=spec.dtype)
        clean = np.clip(np.nan_to_num(stored, nan=0.0, posinf=1.0, neginf=-1.0), -1.0, 1.0)
        values: F32Array = clean.astype(np.float32)
        return values.reshape(-1, channels)
    if spec.dtype is None:  # Packed 24 bit: widen to 4 bytes, low byte zero, shift back.
        raw = np.frombuffer(data, dtype=np.uint8).reshape(-1, 3)
        wide = np.zeros((raw.shape[0], 4), dtype=np.uint8)
        wide[:, 1:] = raw[:, ::-1] if spec.big_endian else raw
        ints: npt.NDArray[np.int32] = wide.view("<i4").reshape(-1) >> 8
        values = ints.astype(np.float32)
    elif spec.name == "S24_32LE":  # 24 bit in the low bytes; sign-extend from bit 23.
        wide32 = np.frombuffer(data, dtype="<i4")
        values = ((wide32 << 8) >> 8).astype(np.float32)
    else:
        values = np.frombuffer(data, dtype=spec.dtype).astype(np.float32)
    if spec.offset:
        values -= np.float32(spec.offset)
    values *= np.float32(1.0 / spec.scale)
    return values.reshape(-1, channels)


class PcmDecoder:
    """Stateful decoder of one PCM stream; see the module docstring.

    ``decode`` returns :class:`AudioFrames` (``samples`` ``(n, channels)`` float32, ``t_ns`` of
    the first frame, ``rate_hz``) or ``None`` when the chunk completed no frame.
    """

    def __init__(self, fmt: AudioFormat) -> None:
        self.format = fmt
        self.spec = check_format(fmt)
        self.frame_bytes = self.spec.width * fmt.channels
        self.frames_out = 0
        """Frames decoded so far."""
        self._pending = b""
        self._next_t_ns = 0

    @property
    def pending_bytes(self) -> int:
        """Bytes of an incomplete frame carried over to the next chunk."""
        return len(self._pending)

    def reset(self) -> None:
        """Drop any carried bytes (e.g. after a gap in the stream)."""
        self._pending = b""

    def set_format(self, fmt: AudioFormat) -> None:
        """Switch to a new ``AudioInfo``; carried bytes are dropped if the format changed."""
        if fmt != self.format:
            spec = check_format(fmt)
            self.format, self.spec = fmt, spec
            self.frame_bytes = spec.width * fmt.channels
            self._pending = b""

    def decode(self, data: bytes | memoryview, t_ns: int | None = None) -> AudioFrames | None:
        """Decode one chunk whose first byte was sampled at ``t_ns`` (int ns; None: unknown)."""
        rate = self.format.rate_hz
        carried = len(self._pending)
        if t_ns is None:
            start_ns = self._next_t_ns
        else:
            start_ns = t_ns - round(carried * 1e9 / (self.frame_bytes * rate))
        buffer = self._pending + bytes(data) if carried else memoryview(data)
        usable = len(buffer) - len(buffer) % self.frame_bytes
        self._pending = bytes(buffer[usable:])
        if not usable:
            return None
        samples = decode_pcm(buffer[:usable], self.spec, self.format.channels)
        n = samples.shape[0]
        self.frames_out += n
        self._next_t_ns = start_ns + round(n * 1e9 / rate)
        return AudioFrames(t_ns=start_ns, samples=samples, rate_hz=rate)

    def decode_many(self, chunks: npt.NDArray[np.uint8],
                    t_ns: npt.NDArray[np.int64]) -> list[AudioFrames] | None:
        """Chunks ``(n, L)`` (one a row, ``L`` bytes each) stamped ``t_ns`` ``(n,)``: the
        frames :meth:`decode` gives for each in turn, decoded in one pass; ``None`` (nothing
        decoded) unless no bytes are carried and ``L`` is a positive whole number of frames."""
        n, length = chunks.shape
        if self._pending or not length or length % self.frame_bytes:
            return None
        if not n:
            return []
        rate, channels = self.format.rate_hz, self.format.channels
        samples = decode_pcm(np.ascontiguousarray(chunks).tobytes(), self.spec, channels)
        per = length // self.frame_bytes
        rows = samples.reshape(n, per, channels)
        self.frames_out += n * per
        stamps = t_ns.tolist()
        self._next_t_ns = stamps[-1] + round(per * 1e9 / rate)
        return [AudioFrames(t_ns=t, samples=rows[i], rate_hz=rate) for i, t in enumerate(stamps)]


def to_mono(samples: F32Array) -> F32Array:
    """Average the channels: ``(n, channels)`` -> ``(n,)`` float32 (``(n,)`` passes through)."""
    arr = np.asarray(samples, dtype=np.float32)
    if arr.ndim == 1:
        return arr
    if arr.ndim != 2:
        raise MessageError(f"audio samples: expected shape (n, channels), got {arr.shape}")
    if arr.shape[1] == 1:
        mono: F32Array = arr[:, 0].copy()
        return mono
    mean: F32Array = arr.mean(axis=1, dtype=np.float32)
    return mean


def concat_frames(blocks: list[AudioFrames]) -> AudioFrames | None:
    """Join consecutive blocks of one stream (``t_ns`` of the first); ``None`` for no blocks."""
    if not blocks:
        return None
    samples = np.concatenate([b.samples for b in blocks], axis=0)
    return AudioFrames(t_ns=blocks[0].t_ns, samples=samples, rate_hz=blocks[0].rate_hz)


class AudioDecoder(Protocol):
    """What :class:`PcmDecoder` and :class:`~ikt_ros.io.mp3.Mp3Decoder` have in common."""

    frames_out: int

    def decode(self, data: bytes | memoryview, t_ns: int | None = None) -> AudioFrames | None:
        """Decode one chunk (see :meth:`PcmDecoder.decode`)."""

    def reset(self) -> None:
        """Forget carried bytes."""

    def set_format(self, fmt: AudioFormat) -> None:
        """Take a new AudioInfo of the same coding."""


def decoder_for(fmt: AudioFormat, current: AudioDecoder | None = None) -> AudioDecoder:
    """The decoder for an AudioInfo: ``current`` updated when it decodes that coding, else new.

    MP3 (``coding_format`` ``mp3``, ``audio/mpeg``...) gets an :class:`~ikt_ros.io.mp3.Mp3Decoder`
    (:class:`MessageError` naming ``format:=wave`` when MP3 cannot be decoded here), PCM a
    :class:`PcmDecoder`; anything else is refused by :func:`check_format`.
    """
    from ikt_ros.io.mp3 import Mp3Decoder, is_mp3_coding

    if is_mp3_coding(fmt.coding_format):
        if isinstance(current, Mp3Decoder):
            current.set_format(fmt)
            return current
        return Mp3Decoder(fmt)
    if isinstance(current, PcmDecoder):
        current.set_format(fmt)
        return current
    return PcmDecoder(fmt)


def sniff_decoder(data: bytes | memoryview) -> AudioDecoder | None:
    """An MP3 decoder when the first audio bytes of a stream are MPEG audio, else None.

    For audio without AudioInfo: PCM cannot be recognised (its rate and sample format are
    unknown), MP3 carries both in its frame headers.
    """
    from ikt_ros.io.mp3 import Mp3Decoder, looks_like_mp3

    return Mp3Decoder() if looks_like_mp3(bytes(data[:4096])) else None
