"""MP3 audio, audio_capture's default (issue 12 item 10): recognised, decoded in streaming fashion.

The fixtures are real MP3 streams: a known signal encoded by libsndfile's LAME encoder (the
``soundfile`` wheels bundle libsndfile with LAME and mpg123), at 16 kHz mono and 160 kbit/s
CBR, which is what audio_capture's defaults (16000 Hz, 1 channel, bitrate 192, capped by LAME
at MPEG-2's 160) give: 720-byte frames of 576 samples, one frame per ``AudioData`` message
(audio_capture publishes each ``lamemp3enc`` buffer as one message). The reference decoding
is libsndfile decoding the whole file at once (which trims the codec delay the file's LAME tag
declares), so the streaming decoder is checked against an independent decode.
"""

from __future__ import annotations

import io
import itertools
from typing import Any

import numpy as np
import pytest
import test_nodes_support as support

from ikt_ros.errors import MessageError
from ikt_ros.features.audio import audio_features
from ikt_ros.io import convert, mp3
from ikt_ros.io.audio import decode_pcm, decoder_for, sample_format, sniff_decoder
from ikt_ros.io.bags import write_bag
from ikt_ros.io.mp3 import LAME_DELAY_SAMPLES, Mp3Decoder, looks_like_mp3, parse_header
from ikt_ros.nodes.feature_extractor import FeatureExtractor
from ikt_ros.records import AudioFormat, BehaviorEventRecord, EventPhase
from ikt_ros.runtime.node import NodeBase
from ikt_ros.runtime.offline import OfflineHost
from ikt_ros.runtime.qos import latched, reliable

soundfile = pytest.importorskip("soundfile")
pytestmark = pytest.mark.skipif(mp3.mp3_unavailable() is not None,
                                reason=f"no MP3 decoder here: {mp3.mp3_unavailable()}")

RATE = 16000
SECONDS = 3.0
NS = 1_000_000_000
T0 = 100 * NS
UR5 = support.profile()


def signal() -> np.ndarray:
    """A 3 s signal whose spectrum changes over time (so time bins differ), float32."""
    n = int(RATE * SECONDS)
    t = np.arange(n) / RATE
    rng = np.random.default_rng(0)
    x = (0.3 * np.sin(2 * np.pi * 440 * t) * (0.5 + 0.5 * np.sin(2 * np.pi * 0.5 * t))
         + 0.2 * np.sin(2 * np.pi * 2500 * t) * (t > 1.5) + 0.01 * rng.standard_normal(n))
    return x.astype(np.float32)


def encode(x: np.ndarray, *, vbr: bool = False) -> bytes:
    """``x`` as an MP3 file (LAME through libsndfile); CBR 160 kbit/s, or VBR."""
    out = io.BytesIO()
    soundfile.write(out, x, RATE, format="MP3", subtype="MPEG_LAYER_III",
                    bitrate_mode="VARIABLE" if vbr else "CONSTANT",
                    compression_level=0.9 if vbr else 0.0)
    return out.getvalue()


def frames_of(data: bytes) -> list[bytes]:
    """The MPEG frames of a file, in order (the first is LAME's Info frame)."""
    out, at = [], 0
    while at < len(data):
        head = parse_header(data, at)
        assert head is not None, f"no frame header at byte {at}"
        out.append(data[at:at + head.length])
        at += head.length
    return out


def driver_messages(data: bytes) -> list[tuple[int, bytes]]:
    """(stamp, bytes) as audio_capture sends them: one frame per message, stamped."""
    frames = frames_of(data)[1:]  # a live stream has no Info frame
    return [(T0 + round(k * 576 * NS / RATE), f) for k, f in enumerate(frames)]


def split(data: bytes, size: int) -> list[tuple[int | None, bytes]]:
    return [(None, data[k:k + size]) for k in range(0, len(data), size)]


def stream(messages: list[tuple[int | None, bytes]]) -> tuple[np.ndarray, list[Any]]:
    decoder = Mp3Decoder()
    blocks = [decoder.decode(data, t) for t, data in messages]
    kept = [b for b in blocks if b is not None]
    return np.concatenate([b.samples for b in kept])[:, 0], kept


@pytest.fixture(scope="module")
def x() -> np.ndarray:
    return signal()


@pytest.fixture(scope="module")
def cbr(x: np.ndarray) -> bytes:
    return encode(x)


def test_frame_headers_and_sniffing(cbr: bytes, x: np.ndarray) -> None:
    frames = frames_of(cbr)
    head = parse_header(frames[1])
    assert head is not None
    assert (head.rate_hz, head.channels, head.samples, head.bitrate_kbps, head.length) == (
        16000, 1, 576, 160, 720)
    assert looks_like_mp3(frames[1])  # one driver message: exactly one frame
    assert looks_like_mp3(b"".join(frames[1:4]))
    assert looks_like_mp3(b"ID3\x04\x00\x00\x00\x00\x00\x10" + bytes(16) + cbr)
    pcm = (x * 32767).astype("<i2").tobytes()
    rng = np.random.default_rng(1)
    noise = [rng.integers(-32768, 32767, 360, dtype=np.int16).astype("<i2").tobytes()
             for _ in range(200)]
    assert not any(looks_like_mp3(pcm[k:k + 720]) for k in range(0, len(pcm), 720))
    assert not any(looks_like_mp3(chunk) for chunk in noise)
    assert not looks_like_mp3(bytes(720))
    assert sniff_decoder(frames[1]) is not None and sniff_decoder(pcm[:720]) is None


@pytest.mark.parametrize("vbr", [False, True], ids=["cbr", "vbr"])
@pytest.mark.parametrize("chunks", ["driver", 333, 17, 5000])
def test_streaming_decode_matches_decoding_the_whole_file(x: np.ndarray, vbr: bool,
                                                          chunks: Any) -> None:
    data = encode(x, vbr=vbr)
    whole, _ = soundfile.read(io.BytesIO(data), dtype="float32")  # gapless: delay trimmed
    if chunks == "driver":
        messages: list[tuple[int | None, bytes]] = list(driver_messages(data))
    else:
        messages = split(b"".join(frames_of(data)[1:]), chunks)
    y, _ = stream(messages)
    n_frames = len(frames_of(data)) - 1
    assert len(y) == n_frames * 576  # every frame, also for VBR (libsndfile alone stops early)
    lag = LAME_DELAY_SAMPLES
    assert np.abs(y[lag:lag + len(whole)] - whole[:len(y) - lag]).max() < 1e-5


def test_blocks_keep_the_stamps(cbr: bytes) -> None:
    messages = driver_messages(cbr)
    _, blocks = stream(list(messages))
    delay_ns = round(LAME_DELAY_SAMPLES * NS / RATE)
    assert blocks[0].t_ns == T0 - delay_ns and blocks[0].rate_hz == RATE
    for before, after in itertools.pairwise(blocks):
        assert abs(after.t_ns - before.t_ns - len(before.samples) * NS / RATE) <= 1


def _trial_features(samples: np.ndarray) -> np.ndarray:
    cfg = UR5.features.audio
    return audio_features(samples, sr=RATE, n_fft=cfg.n_fft, hop_length=cfg.hop_length,
                          n_mels=cfg.n_mels, n_time_bins=cfg.n_time_bins,
                          n_freq_bins=cfg.n_freq_bins, top_db=cfg.top_db)


def test_decoded_features_match_the_pcm_path(x: np.ndarray, cbr: bytes) -> None:
    y, blocks = stream(list(driver_messages(cbr)))
    skip = (T0 - blocks[0].t_ns) * RATE // NS  # samples before the first message's stamp
    trial = y[skip:skip + len(x)]
    reference = _trial_features(x)
    decoded = _trial_features(trial)
    garbage = _trial_features(decode_pcm(cbr[:len(x) * 2 // 2 * 2], sample_format("S16LE"),
                                         1)[:len(x), 0])  # the bytes read as PCM (the old bug)
    assert np.abs(decoded - reference).mean() < 2.0  # dB; measured about 0.9
    assert np.corrcoef(decoded, reference)[0, 1] > 0.95
    assert np.abs(garbage - reference).mean() > 10.0


def test_no_decoder_refuses_naming_format_wave(monkeypatch: pytest.MonkeyPatch,
                                               cbr: bytes) -> None:
    monkeypatch.setattr(mp3, "mp3_unavailable", lambda: "libsndfile 1.0.31 lacks MP3")
    with pytest.raises(MessageError, match="format:=wave"):
        sniff_decoder(frames_of(cbr)[1])
    with pytest.raises(MessageError, match="lacks MP3"):
        decoder_for(AudioFormat(1, RATE, "S16LE", "mp3"))


# -- the live extractor and ikt extract ---------------------------------------------------------


class AudioSender(NodeBase):
    """Publishes behavior events, AudioInfo and AudioDataStamped on the UR5 topics."""

    NODE_NAME = "audio_sender"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.audio = self.create_publisher(
            self.get_message("audio_common_msgs/msg/AudioDataStamped"), UR5.topics.audio,
            reliable(1000))
        self.info = self.create_publisher(self.get_message("audio_common_msgs/msg/AudioInfo"),
                                          UR5.topics.audio_info, reliable(1))
        self.events = self.create_publisher(self.get_message("ikt_ros_msgs/msg/BehaviorEvent"),
                                            UR5.topics.events, latched(10))
        self.features: list[Any] = []
        self.create_subscription(self.get_message("ikt_ros_msgs/msg/TrialFeatures"),
                                 "/ikt/trial_features", self.features.append, reliable(10))

    def event(self, t_ns: int, phase: EventPhase) -> None:
        record = BehaviorEventRecord(t_ns=t_ns, robot="ur5", behavior="shake",
                                     object_label="blue-rice-100g", trial=0, phase=phase)
        self.events.publish(convert.behavior_event_msg(record, lookup=self.get_message))


def _events() -> list[tuple[int, EventPhase]]:
    return [(T0, EventPhase.START), (T0 + int(SECONDS * NS), EventPhase.END)]


def _live_audio_features(messages: list[tuple[int, bytes]], info: AudioFormat | None
                         ) -> tuple[np.ndarray, Any]:
    host = OfflineHost(parameters={"feature_extractor": {"modalities": "audio",
                                                         "diagnostics_period_s": 0.0}})
    node = host.add_node(FeatureExtractor)
    sender = host.add_node(AudioSender)
    if info is not None:
        sender.info.publish(convert.audio_info_msg(info, lookup=sender.get_message))
    (start, start_phase), (end, end_phase) = _events()
    sender.event(start, start_phase)
    for t_ns, data in messages:
        sender.audio.publish(convert.audio_msg(data, t_ns, lookup=sender.get_message))
        host.spin_until_idle()
    sender.event(end, end_phase)
    host.flush()
    assert len(sender.features) == 1, node.health.rejected_by_topic()
    (modality,) = [m for m in sender.features[0].modalities if m.name == "audio"]
    return np.asarray(modality.data, dtype=np.float64), node


def _pcm_messages(x: np.ndarray) -> list[tuple[int, bytes]]:
    pcm = (np.clip(x, -1, 1) * 32767).astype("<i2").tobytes()
    step = 1024  # bytes
    return [(T0 + round(k // 2 * NS / RATE), pcm[k:k + step]) for k in range(0, len(pcm), step)]


@pytest.mark.parametrize("with_info", [True, False], ids=["audioinfo-mp3", "no-audioinfo"])
def test_live_extractor_decodes_mp3(x: np.ndarray, cbr: bytes, with_info: bool) -> None:
    pcm_features, _ = _live_audio_features(_pcm_messages(x), AudioFormat(1, RATE, "S16LE",
                                                                         "wave"))
    info = AudioFormat(1, RATE, "S16LE", "mp3", bitrate=192) if with_info else None
    mp3_features, node = _live_audio_features(driver_messages(cbr), info)
    assert node.health.total_rejected() == 0
    assert np.abs(mp3_features - pcm_features).mean() < 2.0
    assert np.corrcoef(mp3_features, pcm_features)[0, 1] > 0.95


def test_ikt_extract_decodes_mp3_without_audioinfo(tmp_path: Any, x: np.ndarray,
                                                   cbr: bytes) -> None:
    from ikt_ros.extract import extract_bags

    def bag(name: str, audio: list[tuple[int, bytes]]) -> Any:
        msgs = [(UR5.topics.events, "ikt_ros_msgs/msg/BehaviorEvent", t,
                 convert.behavior_event_msg(BehaviorEventRecord(
                     t_ns=t, robot="ur5", behavior="shake", object_label="blue-rice-100g",
                     trial=0, phase=phase))) for t, phase in _events()]
        msgs += [(UR5.topics.audio, "audio_common_msgs/msg/AudioDataStamped", t,
                  convert.audio_msg(data, t)) for t, data in audio]
        return write_bag(tmp_path / name, sorted(msgs, key=lambda m: m[2]))

    mp3_set, mp3_summary = extract_bags([bag("mp3", driver_messages(cbr))], UR5)
    pcm_set, _ = extract_bags([bag("pcm", _pcm_messages(x))], UR5)
    assert any("MP3 audio recognised" in note for note in mp3_summary.notes)
    assert not mp3_summary.failed_messages
    context = next(c for c in mp3_set.contexts("ur5") if c.modality == "audio")
    got = mp3_set.block("ur5", context).X[0]
    want = pcm_set.block("ur5", context).X[0]
    assert np.abs(got - want).mean() < 2.0


def test_ikt_inspect_checks_mp3_audio(tmp_path: Any, x: np.ndarray, cbr: bytes) -> None:
    from ikt_ros.io.inspect import inspect_bag

    info = convert.audio_info_msg(AudioFormat(1, RATE, "S16LE", "mp3", bitrate=192))

    def problems(name: str, audio: list[tuple[int, bytes]]) -> str:
        msgs = [(UR5.topics.audio_info, "audio_common_msgs/msg/AudioInfo", T0, info)]
        msgs += [(UR5.topics.audio, "audio_common_msgs/msg/AudioDataStamped", t,
                  convert.audio_msg(data, t)) for t, data in audio]
        return "\n".join(inspect_bag(write_bag(tmp_path / name, msgs)).problems)

    assert "mp3" not in problems("mp3", driver_messages(cbr)).lower()
    assert "AudioInfo says mp3 but the audio holds no MPEG audio frames" in problems(
        "pcm", _pcm_messages(x))
