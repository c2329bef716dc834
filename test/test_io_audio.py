"""PCM decoding: every sample format, samples split across messages, timestamps, refusals."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ikt_ros.errors import MessageError
from ikt_ros.io import bags, convert
from ikt_ros.io.audio import (
    SAMPLE_FORMATS,
    PcmDecoder,
    check_format,
    concat_frames,
    decode_pcm,
    sample_format,
    to_mono,
)
from ikt_ros.records import AudioFormat, AudioFrames

RATE = 16000
T0 = 1_700_000_000_000_000_000


def encode(values: np.ndarray, name: str) -> bytes:
    """Reference encoder: float values in [-1, 1) -> PCM bytes of format ``name``."""
    spec = SAMPLE_FORMATS[name]
    if spec.is_float:
        return values.astype(spec.dtype).tobytes()
    bits = {"U8": 8, "S8": 8, "S16LE": 16, "S16BE": 16, "S24LE": 24, "S24BE": 24,
            "S24_32LE": 24, "S32LE": 32, "S32BE": 32}[name]
    ints = np.round(values.astype(np.float64) * 2 ** (bits - 1)).astype(np.int64)
    ints = np.clip(ints, -(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
    if name == "U8":
        return (ints + 128).astype(np.uint8).tobytes()
    if name in ("S24LE", "S24BE"):
        le = (ints & 0xFFFFFF).astype("<u4").view(np.uint8).reshape(-1, 4)[:, :3]
        return (le[:, ::-1] if name == "S24BE" else le).tobytes()
    return ints.astype(spec.dtype).tobytes()


def fmt(name: str, channels: int = 1, coding: str = "wave") -> AudioFormat:
    return AudioFormat(channels=channels, rate_hz=RATE, sample_format=name, coding_format=coding)


@pytest.mark.parametrize("name", sorted(SAMPLE_FORMATS))
@pytest.mark.parametrize("channels", [1, 2])
def test_each_format_decodes_with_a_split_sample(name: str, channels: int) -> None:
    rng = np.random.default_rng(3)
    values = rng.uniform(-1, 1, size=(101, channels)).astype(np.float32)
    values[0] = -1.0
    data = encode(values.reshape(-1), name)
    width = SAMPLE_FORMATS[name].width
    frame = width * channels
    cut = 37 * frame + frame // 2  # inside a sample (width > 1) or between channels of a frame
    decoder = PcmDecoder(fmt(name, channels))
    parts = [decoder.decode(data[:cut], T0), decoder.decode(data[cut:], T0 + 1)]
    out = concat_frames([p for p in parts if p is not None])
    assert out is not None
    assert out.samples.shape == (101, channels)
    assert out.samples.dtype == np.float32
    assert decoder.pending_bytes == 0
    tolerance = 1e-6 if SAMPLE_FORMATS[name].is_float else 2.0 ** (1 - 8 * min(width, 3))
    np.testing.assert_allclose(out.samples, values, atol=tolerance)
    assert out.samples.min() >= -1.0 and out.samples.max() <= 1.0


def test_integer_extremes_map_into_minus_one_one() -> None:
    spec = sample_format("S16LE")
    samples = decode_pcm(np.array([-32768, 0, 32767], "<i2").tobytes(), spec, 1)
    np.testing.assert_allclose(samples[:, 0], [-1.0, 0.0, 32767 / 32768])
    u8 = decode_pcm(bytes([0, 128, 255]), sample_format("U8"), 1)
    np.testing.assert_allclose(u8[:, 0], [-1.0, 0.0, 127 / 128])
    s24 = decode_pcm(bytes([0x00, 0x00, 0x80, 0xFF, 0xFF, 0x7F]), sample_format("S24LE"), 1)
    np.testing.assert_allclose(s24[:, 0], [-1.0, (2**23 - 1) / 2**23])
    floats = decode_pcm(np.array([2.0, np.nan, -np.inf], "<f4").tobytes(),
                        sample_format("F32LE"), 1)
    np.testing.assert_array_equal(floats[:, 0], [1.0, 0.0, -1.0])
    loose = decode_pcm(np.array([0x00800000], "<u4").tobytes(), sample_format("S24_32LE"), 1)
    np.testing.assert_allclose(loose[:, 0], [-1.0])  # high byte not sign-extended on the wire


@settings(max_examples=150, deadline=None, derandomize=True)
@given(
    name=st.sampled_from(sorted(SAMPLE_FORMATS)),
    channels=st.integers(1, 3),
    n_frames=st.integers(0, 60),
    cuts=st.lists(st.integers(0, 10_000), max_size=8),
    seed=st.integers(0, 2**16),
)
def test_any_split_decodes_to_the_same_samples(
    name: str, channels: int, n_frames: int, cuts: list[int], seed: int
) -> None:
    width = SAMPLE_FORMATS[name].width
    rng = np.random.default_rng(seed)
    data = rng.integers(0, 256, size=n_frames * width * channels, dtype=np.uint8).tobytes()
    whole = PcmDecoder(fmt(name, channels)).decode(data, T0)
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    decoder = PcmDecoder(fmt(name, channels))
    blocks = [decoder.decode(data[a:b], T0) for a, b in itertools.pairwise(points)]
    joined = concat_frames([b for b in blocks if b is not None])
    if whole is None:
        assert joined is None
        return
    assert joined is not None
    np.testing.assert_array_equal(joined.samples, whole.samples)
    assert decoder.frames_out == n_frames
    assert decoder.pending_bytes == 0


def test_timestamps_account_for_carried_partial_frames() -> None:
    decoder = PcmDecoder(fmt("S16LE", channels=2))  # 4-byte frames
    first = decoder.decode(bytes(4 * 10 + 2), T0)  # 10 frames + half a frame carried
    assert first is not None and first.t_ns == T0 and first.samples.shape == (10, 2)
    t1 = T0 + 10 * 62_500 + 31_250  # stamp of the next chunk's first byte
    second = decoder.decode(bytes(2 + 4 * 5), t1)
    assert second is not None and second.samples.shape == (6, 2)
    assert second.t_ns == T0 + 10 * 62_500  # the carried frame began in the first chunk
    third = decoder.decode(bytes(8))  # unstamped AudioData: continues the stream
    assert third is not None and third.t_ns == T0 + 16 * 62_500
    assert decoder.decode(b"\x00", T0) is None
    assert decoder.pending_bytes == 1
    decoder.reset()
    assert decoder.pending_bytes == 0


def test_stream_from_a_bag_decodes_like_the_whole(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    values = rng.uniform(-1, 1, size=(4000, 2)).astype(np.float32)
    data = encode(values.reshape(-1), "S16LE")
    cuts = np.sort(rng.choice(len(data), size=20, replace=False))
    info = fmt("S16LE", channels=2)
    msgs = [("/audio/audio_info", "audio_common_msgs/msg/AudioInfo", T0,
             convert.audio_info_msg(info))]
    for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True):
        t = T0 + int(a * 1e9 / (4 * RATE))
        msgs.append(("/audio/audio_stamped", "audio_common_msgs/msg/AudioDataStamped", t,
                     convert.audio_msg(data[a:b], t)))
    path = bags.write_bag(tmp_path / "bag", msgs)
    decoder = None
    blocks: list[AudioFrames] = []
    for m in bags.read_messages(path):
        if m.topic == "/audio/audio_info":
            decoder = PcmDecoder(convert.audio_format_from_msg(m.msg))
        else:
            assert decoder is not None
            t_ns, payload = convert.audio_payload(m.msg)
            block = decoder.decode(payload, t_ns)
            if block is not None:
                blocks.append(block)
    out = concat_frames(blocks)
    assert out is not None and out.t_ns == T0 and out.rate_hz == RATE
    np.testing.assert_allclose(out.samples, values, atol=2**-15)
    frames_before = 0
    for block in blocks:  # each block is stamped with its first frame's time
        assert abs(block.t_ns - (T0 + frames_before * 1e9 / RATE)) <= 2
        frames_before += block.samples.shape[0]


def test_mp3_and_bad_formats_are_refused() -> None:
    with pytest.raises(MessageError, match=r"'mp3' audio cannot be decoded.*format:=wave"):
        PcmDecoder(fmt("S16LE", coding="mp3"))
    with pytest.raises(MessageError, match="S16LE"):
        check_format(fmt("S17LE"))
    with pytest.raises(MessageError, match="channels"):
        check_format(AudioFormat(0, RATE, "S16LE", "wave"))
    with pytest.raises(MessageError, match="sample_rate"):
        check_format(AudioFormat(1, 0, "S16LE", "wave"))
    assert sample_format("").name == "S16LE"
    assert sample_format("f32").name == "F32LE"
    assert check_format(fmt("S16LE", coding="PCM")).name == "S16LE"


def test_format_switch_drops_carried_bytes() -> None:
    decoder = PcmDecoder(fmt("S16LE"))
    decoder.decode(b"\x01", T0)
    decoder.set_format(fmt("S16LE"))
    assert decoder.pending_bytes == 1
    decoder.set_format(fmt("F32LE"))
    assert decoder.pending_bytes == 0 and decoder.frame_bytes == 4


def test_to_mono() -> None:
    stereo = np.array([[1.0, 0.0], [0.5, -0.5]], dtype=np.float32)
    np.testing.assert_array_equal(to_mono(stereo), [0.5, 0.0])
    assert to_mono(stereo).dtype == np.float32
    np.testing.assert_array_equal(to_mono(stereo[:, :1]), [1.0, 0.5])
    np.testing.assert_array_equal(to_mono(np.zeros(3, np.float32)), np.zeros(3))
    with pytest.raises(MessageError, match="shape"):
        to_mono(np.zeros((2, 2, 2), np.float32))
    assert concat_frames([]) is None


@pytest.mark.parametrize(("fmt_name", "channels"), [("S16LE", 1), ("S16LE", 2), ("S24LE", 2),
                                                     ("F32LE", 1), ("U8", 1), ("S16BE", 3)])
def test_decode_many_equals_decode_one_by_one(fmt_name: str, channels: int) -> None:
    fmt = AudioFormat(channels=channels, rate_hz=16000, sample_format=fmt_name,
                      coding_format="wave")
    one, many = PcmDecoder(fmt), PcmDecoder(fmt)
    frame = one.frame_bytes
    rng = np.random.default_rng(3)
    chunks = rng.integers(0, 256, size=(7, 40 * frame), dtype=np.uint8)
    stamps = 10**9 + np.arange(7, dtype=np.int64) * 2_500_000
    expected = [one.decode(row.tobytes(), int(t)) for row, t in zip(chunks, stamps, strict=True)]
    got = many.decode_many(chunks, stamps)
    assert got is not None and len(got) == len(expected)
    for a, b in zip(expected, got, strict=True):
        assert a is not None and (a.t_ns, a.rate_hz) == (b.t_ns, b.rate_hz)
        np.testing.assert_array_equal(a.samples, b.samples)
        assert a.samples.dtype == b.samples.dtype and a.samples.shape == b.samples.shape
    assert (one.frames_out, one._next_t_ns) == (many.frames_out, many._next_t_ns)
    # not one pass: a partial frame per chunk, or bytes carried from an earlier chunk
    if frame > 1:
        assert many.decode_many(chunks[:, :-1], stamps) is None
        many.decode(b"\x00", None)
        assert many.pending_bytes and many.decode_many(chunks, stamps) is None
