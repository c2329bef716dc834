"""Bounded mutation fuzzing of the parsers: bags, trial tables, bundle manifests, upstream pickles,
profiles and node parameter files, trial tables with hostile numbers, and dataset / bundle arrays
with hostile ``.npy`` headers and declared compressed sizes (issue 13).

Property: any mutated input either parses or raises one of the package's documented errors
(:class:`ikt_ros.errors.IktError` and its subclasses) -- never another exception type, never a
hang (each input gets :data:`HANG_S` seconds of wall time, enforced with ``SIGALRM``).

Each target mutates a real, valid seed file (written by rosbags, the ``mcap`` library or the
package) with a seeded RNG for a wall-clock budget of a few seconds (:data:`BUDGET_S`; scale it
with ``IKT_FUZZ_SCALE``, e.g. ``IKT_FUZZ_SCALE=20`` for a longer local run, and pick other
mutants with ``IKT_FUZZ_SEED``). A failure names the
target, the iteration and the seed, so ``fuzz(..., seed=S, start=I)`` reproduces it.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import random
import shutil
import signal
import time
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import test_nodes_support as support
from faults_support import reseal, session, trials, write_mcap, write_ros1

from ikt_ros.bundle import load_bundle
from ikt_ros.config import load_profile
from ikt_ros.errors import IktError
from ikt_ros.io.bags import BagReader, write_bag
from ikt_ros.io.upstream import safe_load_pickle
from ikt_ros.runtime.params import load_params_file
from ikt_ros.trial_table import parse_trial_table, read_trial_table

SCALE = float(os.environ.get("IKT_FUZZ_SCALE", "1"))
BUDGET_S = 2.5 * SCALE
"""Wall-clock budget per target (the whole set stays well under 30 s in CI)."""
MAX_CASES = int(400 * SCALE)
SEED = int(os.environ.get("IKT_FUZZ_SEED", "0"))
"""The mutation seed (``IKT_FUZZ_SEED``): another seed explores other mutants of each input."""
MIN_CASES = 8  # fewer than this in the budget means the machine is far too slow to tell
HANG_S = 10
INTERESTING = (0, 1, 0x7F, 0x80, 0xFF, 0x7FFF, 0xFFFF, 0x7FFFFFFF, 0xFFFFFFFF, 2**63 - 1,
               2**64 - 1)


class Hang(Exception):
    """One input took longer than HANG_S."""


@contextmanager
def _deadline(seconds: int) -> Iterator[None]:
    if not hasattr(signal, "setitimer"):  # pragma: no cover - not on Linux CI
        yield
        return

    def on_alarm(signum: int, frame: Any) -> None:
        raise Hang(f"no result after {seconds} s")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def mutate(data: bytes, rng: random.Random) -> bytes:
    """1-4 random edits: bit flips, overwritten / inserted / deleted runs, cut, odd integers."""
    out = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        if not out:
            out += bytes([rng.randrange(256)])
        op = rng.randrange(7)
        at = rng.randrange(len(out))
        if op == 0:
            out[at] ^= 1 << rng.randrange(8)
        elif op == 1:
            n = rng.randint(1, 64)
            out[at: at + n] = bytes(rng.randrange(256) for _ in range(n))
        elif op == 2:
            out[at:at] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
        elif op == 3:
            del out[at: at + rng.randint(1, 256)]
        elif op == 4:
            del out[at:]
        elif op == 5:
            width = rng.choice((2, 4, 8))
            value = rng.choice(INTERESTING) % (1 << (8 * width))
            out[at: at + width] = value.to_bytes(width, "little")
        else:
            n = rng.randint(1, 128)
            out[at:at] = out[at: at + n]
    return bytes(out)


def fuzz(name: str, seed_input: bytes, check: Callable[[bytes], None], *, seed: int = SEED,
         start: int = 0, budget_s: float = BUDGET_S) -> int:
    """Run ``check`` on mutants of ``seed_input`` for ``budget_s``; returns the cases run."""
    began = time.monotonic()
    case = start
    while case - start < MAX_CASES and time.monotonic() - began < budget_s:
        rng = random.Random(f"{name}:{seed}:{case}")
        mutant = mutate(seed_input, rng)
        try:
            with _deadline(HANG_S):
                check(mutant)
        except IktError:
            pass  # a documented error: the property holds
        except Hang as err:
            pytest.fail(f"{name}: case {case} (seed {seed}) hangs: {err}")
        except Exception as err:  # noqa: BLE001 - the property: nothing but IktError escapes
            pytest.fail(f"{name}: case {case} (seed {seed}) raised {type(err).__name__}: {err}")
        case += 1
    assert case - start >= MIN_CASES, f"{name}: only {case - start} cases in {budget_s} s"
    return case - start


# -- bags -----------------------------------------------------------------------------------------


def _read_bag(path: Path) -> None:
    for recover in (False, True):
        try:
            with BagReader(path, recover=recover) as bag:
                _ = bag.topics, bag.message_count, bag.start_ns, bag.end_ns, bag.losses
                for _message in bag.messages(on_error="skip"):
                    pass
        except IktError:
            continue


def _bag_target(tmp_path: Path, suffix: str, data: bytes) -> Callable[[bytes], None]:
    target = tmp_path / f"mutant{suffix}"

    def check(mutant: bytes) -> None:
        target.write_bytes(mutant)
        _read_bag(target)

    return check


@pytest.fixture(scope="module")
def seed_bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    base = tmp_path_factory.mktemp("fuzz-seeds")
    msgs = session(trials(1), audio=False)[:120]
    rosbag2 = write_bag(base / "r2", msgs)
    sqlite = write_bag(base / "db", msgs, storage="sqlite3")
    ros1_msgs = [m for m in msgs if m[0] in ("/wrench", "/joint_states")]
    return {
        ".mcap": next(rosbag2.glob("*.mcap")).read_bytes(),
        "-zstd.mcap": write_mcap(base / "z.mcap", msgs, chunk_size=4000).read_bytes(),
        ".db3": next(sqlite.glob("*.db3")).read_bytes(),
        ".bag": write_ros1(base / "b.bag", ros1_msgs, compression="bz2",
                           chunk_threshold=4000).read_bytes(),
    }


@pytest.mark.parametrize("kind", [".mcap", "-zstd.mcap", ".db3", ".bag"])
def test_fuzz_bag_parsing(seed_bags: dict[str, bytes], tmp_path: Path, kind: str) -> None:
    data = seed_bags[kind]
    _read_bag_bytes = _bag_target(tmp_path, kind if kind != "-zstd.mcap" else ".mcap", data)
    _read_bag_bytes(data)  # the seed itself reads
    fuzz(f"bag{kind}", data, _read_bag_bytes)


# -- trial tables ---------------------------------------------------------------------------------

TABLE = (
    "start_s,end_s,behavior,object,trial\n"
    "# a comment\n"
    "1700000012.250,1700000015.250,shake,red-rice-100g,0\n"
    "1700000020.0,1700000023.5,drop,,1\n"
    "\n"
    "1700000030,1700000031.000000001,push,\"blue-pasta-22g\",2\n"
)


def test_fuzz_trial_table_parsing(tmp_path: Path) -> None:
    path = tmp_path / "table.csv"

    def check(mutant: bytes) -> None:
        rows = parse_trial_table(mutant.decode("utf-8", "replace").splitlines())
        assert all(r.end_ns > r.start_ns >= 0 for r in rows)
        path.write_bytes(mutant)
        read_trial_table(path)  # bytes that are not UTF-8 too

    assert len(parse_trial_table(TABLE.splitlines())) == 3
    fuzz("trial-table", TABLE.encode(), check, budget_s=BUDGET_S / 2)


# -- bundle manifests -----------------------------------------------------------------------------

ODD_VALUES: tuple[Any, ...] = (None, 0, -1, 2**70, 1.5, float("nan"), "", "x" * 300, [], {},
                               [1, "a"], {"a": {"b": []}}, True)


def _edit_json(value: Any, rng: random.Random) -> Any:
    """Replace, delete or retype one node of a JSON tree (returns the new tree)."""
    if isinstance(value, dict) and value and rng.random() < 0.8:
        key = rng.choice(sorted(value))
        out = dict(value)
        if rng.random() < 0.15:
            del out[key]
        else:
            out[key] = _edit_json(value[key], rng)
        return out
    if isinstance(value, list) and value and rng.random() < 0.8:
        out_list = list(value)
        i = rng.randrange(len(value))
        out_list[i] = _edit_json(value[i], rng)
        return out_list
    return rng.choice(ODD_VALUES)


def test_fuzz_bundle_manifest_parsing(tmp_path_factory: pytest.TempPathFactory,
                                      tmp_path: Path) -> None:
    bundle = support.synthetic_bundle(tmp_path_factory.getbasetemp())
    copy = tmp_path / "bundle"
    shutil.copytree(bundle, copy)
    manifest_path = copy / "manifest.json"
    original = manifest_path.read_bytes()
    tree = json.loads(original)
    load_bundle(copy)

    def check(mutant: bytes) -> None:
        rng = random.Random(mutant)
        structural = rng.random() < 0.6  # valid JSON with one odd field, else byte level
        manifest_path.write_bytes(json.dumps(_edit_json(tree, rng)).encode() if structural
                                  else mutant)
        if rng.random() < 0.8:  # reach the parser behind the checksum (else: refused by it)
            reseal(copy)
        load_bundle(copy)

    fuzz("bundle-manifest", original, check)


# -- the upstream importer's unpickler ------------------------------------------------------------


def test_fuzz_upstream_pickle_parsing(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    plain = {"shake": {"force": {i: rng.normal(size=(1, 3, 4)) for i in range(3)}},
             "grasp": {"objects": {"a", "b"}, "trials": ["trial-0"]}}
    path = tmp_path / "data.bin"

    def check(mutant: bytes) -> None:
        path.write_bytes(mutant)
        safe_load_pickle(path)

    for protocol in (2, 4):
        fuzz(f"pickle-{protocol}", pickle.dumps(plain, protocol=protocol), check,
             budget_s=BUDGET_S / 2)


# -- profiles and node parameter files (issue 13) -------------------------------------------------

CONFIG = Path(__file__).resolve().parents[1] / "config"


def _yaml_target(tmp_path: Path, name: str,
                 load: Callable[[Path], Any]) -> Callable[[bytes], None]:
    path = tmp_path / name

    def check(mutant: bytes) -> None:
        path.write_bytes(mutant)
        load(path)

    return check


def _check_profile(path: Path) -> None:
    profile = load_profile(str(path))
    profile.features.validate()  # whatever loads is within the schema's ranges
    assert 16 <= profile.features.audio.n_fft <= 65_536
    assert 0 < profile.max_trial_s <= 3600


@pytest.mark.parametrize("name", ["ur5.yaml", "ur5_nodes.yaml"])
def test_fuzz_profile_and_parameter_files(tmp_path: Path, name: str) -> None:
    seed_text = (CONFIG / name).read_bytes()
    load = _check_profile if name == "ur5.yaml" else load_params_file
    check = _yaml_target(tmp_path, name, load)
    check(seed_text)
    lines = seed_text.decode().splitlines(keepends=True)

    def structural(mutant: bytes) -> None:
        rng = random.Random(mutant)
        if rng.random() < 0.5:  # one value replaced by a hostile scalar, alias or nesting
            i = rng.randrange(len(lines))
            key, sep, _ = lines[i].partition(":")
            value = rng.choice(HOSTILE_YAML)
            edited = f"{key}{sep} {value}\n" if sep else lines[i]
            text = "".join([*lines[:i], edited, *lines[i + 1:]])
            mutant = text.encode()
        check(mutant)

    fuzz(f"yaml-{name}", seed_text, structural, budget_s=BUDGET_S / 2)


HOSTILE_YAML = ("null", "~", "true", "1.5", ".nan", "-.inf", "1e308", "1000000000", "-1", "[]",
                "{}", "[1, [2, [3]]]", "'x'", "!!binary aGVsbG8=", "&a [*a]", "*nowhere",
                "!!python/object:os.system ls", "[" * 200 + "]" * 200, '"\\u0000"',
                "0x7fffffffffffffff", "2001-12-14", "|\n  text")


# -- trial tables with hostile numbers ------------------------------------------------------------

HOSTILE_NUMBERS = ("nan", "-inf", "1e308", "-0", "0x10", "1_000", "9" * 400, "1e-400", "+.5",
                   "  7 ", "1,5", "", "٣", "18446744073709551616", "9.3e18", "-1e-9")


def test_fuzz_trial_tables_with_hostile_numbers(tmp_path: Path) -> None:
    path = tmp_path / "table.csv"
    rows = [line.split(",") for line in TABLE.splitlines()]

    def check(mutant: bytes) -> None:
        rng = random.Random(mutant)
        out = [list(r) for r in rows]
        for _ in range(rng.randint(1, 3)):
            r = rng.choice([i for i, row in enumerate(out) if len(row) == 5 and i > 0])
            out[r][rng.choice((0, 1, 4))] = rng.choice(HOSTILE_NUMBERS)
        path.write_text("\n".join(",".join(r) for r in out) + "\n", encoding="utf-8")
        for row in read_trial_table(path):
            assert 0 <= row.start_ns < row.end_ns < 2**63 and row.trial >= 0

    fuzz("trial-table-numbers", TABLE.encode(), check, budget_s=BUDGET_S / 2)


# -- datasets and bundles with hostile .npy headers and compressed sizes --------------------------

def _hostile_npz(payload: bytes, rng: random.Random) -> bytes:
    """Edit a .npz: a shape in some .npy header, a declared size in the zip, or bytes."""
    data = bytearray(payload)
    op = rng.randrange(3)
    if op == 0:  # the archive's entries are stored deflated: rebuild one with an odd header
        src = zipfile.ZipFile(io.BytesIO(payload))
        out = io.BytesIO()
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
            names = src.namelist()
            victim = rng.choice(names)
            for name in names:
                raw = src.read(name)
                if name == victim:
                    shape = tuple(rng.choice((0, 1, 3, 2**31, 10**12, 2**62, -1))
                                  for _ in range(rng.randint(0, 3)))
                    descr = rng.choice(("<f8", "<i8", "|O", "<U100000", "|V0", "<f16"))
                    head = f"{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}"
                    header = head.ljust(118) + "\n"
                    raw = b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + \
                        header.encode() + raw[128:]
                dst.writestr(name, raw)
        return out.getvalue()
    if op == 1:  # a declared (de)compressed size in a local or central header
        sig, offsets = rng.choice(((b"PK\x03\x04", (18, 22)), (b"PK\x01\x02", (20, 24))))
        spots = [i for i in range(len(data)) if data[i:i + 4] == sig]
        if spots:
            at = rng.choice(spots) + rng.choice(offsets)
            data[at:at + 4] = rng.choice(INTERESTING[:9]).to_bytes(4, "little")
        return bytes(data)
    return mutate(payload, rng)


def test_fuzz_dataset_and_bundle_arrays(tmp_path_factory: pytest.TempPathFactory,
                                        tmp_path: Path) -> None:
    from conftest import synthetic_dataset

    from ikt_ros.dataset import FeatureDataset, index_digest

    ds = synthetic_dataset("toy", objects=8, trials=2, behaviors=("hold",)).save(tmp_path / "ds")
    bundle = tmp_path / "bundle"
    shutil.copytree(support.synthetic_bundle(tmp_path_factory.getbasetemp()), bundle)
    seeds = {"ds": (ds / "arrays.npz").read_bytes(),
             "bundle": (bundle / "arrays.npz").read_bytes()}

    def check_ds(mutant: bytes) -> None:
        payload = _hostile_npz(seeds["ds"], random.Random(mutant))
        (ds / "arrays.npz").write_bytes(payload)
        index = json.loads((ds / "index.json").read_text(encoding="utf-8"))
        index["arrays_sha256"] = hashlib.sha256(payload).hexdigest()  # past the checksum
        index["index_sha256"] = index_digest(index)
        (ds / "index.json").write_text(json.dumps(index), encoding="utf-8")
        FeatureDataset.load(ds)

    def check_bundle(mutant: bytes) -> None:
        payload = _hostile_npz(seeds["bundle"], random.Random(mutant))
        (bundle / "arrays.npz").write_bytes(payload)
        manifest = json.loads((bundle / "manifest.json").read_text(encoding="utf-8"))
        manifest["files"]["arrays.npz"] = hashlib.sha256(payload).hexdigest()
        (bundle / "manifest.json").write_text(json.dumps(manifest), encoding="utf-8")
        load_bundle(reseal(bundle))

    fuzz("dataset-arrays", seeds["ds"], check_ds, budget_s=BUDGET_S / 2)
    fuzz("bundle-arrays", seeds["bundle"], check_bundle, budget_s=BUDGET_S / 2)


def test_fuzz_mp3_stream_decoding() -> None:
    """A damaged MP3 stream (audio_common's default coding), fed in message-sized pieces as a
    live node or an extraction feeds it: decoded frames or MessageError, never another
    exception. (Session 10: 42,600 mutants in a 60 s local run found nothing.)"""
    from ikt_ros.io import mp3

    if mp3.mp3_unavailable() is not None:
        pytest.skip(f"no MP3 decoder here: {mp3.mp3_unavailable()}")
    soundfile = pytest.importorskip("soundfile")
    t = np.arange(16000) / 16000
    encoded = io.BytesIO()
    soundfile.write(encoded, (0.3 * np.sin(2 * np.pi * 440 * t)).astype(np.float32), 16000,
                    format="MP3", subtype="MPEG_LAYER_III")
    original = encoded.getvalue()

    def check(mutant: bytes) -> None:
        decoder = mp3.Mp3Decoder()
        piece = 64 + len(mutant) % 1000  # message sizes vary with the mutant
        for at in range(0, len(mutant), piece):
            frames = decoder.decode(mutant[at:at + piece], 10**9 + at * 1000)
            if frames is not None:
                assert np.all(np.isfinite(frames.samples))

    assert mp3.Mp3Decoder().decode(original, 10**9) is not None
    fuzz("mp3-stream", original, check, budget_s=BUDGET_S / 2)
