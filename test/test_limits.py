"""Property-based tests (hypothesis) of the bounded readers (issue 13, classes 4 and 5).

``load_npz`` (``.npy`` headers checked before loading), ``read_bounded`` (size bound, regular
files only) and ``parse_yaml`` (depth and alias-expansion bounds): for any input they return
exactly what the input holds or raise the caller's error, never allocate from an unchecked size
and never raise anything else.
"""

from __future__ import annotations

import io
import math
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ikt_ros.config import parse_yaml
from ikt_ros.errors import BundleError, ConfigError
from ikt_ros.files import read_bounded
from ikt_ros.io.arrays import ARRAY_KINDS, load_npz
from ikt_ros.limits import MAX_YAML_DEPTH

BOUNDED = settings(max_examples=120, deadline=None, derandomize=True,
                   suppress_health_check=[HealthCheck.too_slow,
                                          HealthCheck.function_scoped_fixture])
LIMIT = 1 << 16  # bytes: small, so that a bound is crossed often

DTYPES = ("<f8", "<i4", "|u1", "<c16", "|b1", "<U3", "|O", "|V8", "<f2")
DIMS = st.one_of(st.integers(0, 40), st.sampled_from((2**31, 10**12, 2**62, 2**63 - 1)))


def _entry(shape: tuple[int, ...], descr: str, data: bytes) -> bytes:
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": descr, "fortran_order": False, "shape": shape})
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("a.npy", header.getvalue() + data)
    return out.getvalue()


@BOUNDED
@given(shape=st.lists(DIMS, max_size=3).map(tuple), descr=st.sampled_from(DTYPES),
       exact=st.booleans(), extra=st.integers(-16, 16))
def test_npy_headers_load_exactly_or_are_refused(shape: tuple[int, ...], descr: str,
                                                 exact: bool, extra: int) -> None:
    dtype = np.dtype(descr)
    nbytes = math.prod(shape) * dtype.itemsize
    size = nbytes if exact and nbytes <= LIMIT else max(0, min(nbytes, 64) + extra)
    payload = _entry(shape, descr, bytes(size))
    try:
        arrays = load_npz(payload, "a.npz", error=BundleError, limit=LIMIT)
    except BundleError:
        # numpy itself refuses a shape whose non-zero dimensions overflow its index type
        overflow = math.prod(d for d in shape if d) * max(dtype.itemsize, 1) >= 2**63
        refused_kind = dtype.kind not in ARRAY_KINDS  # complex, records: not ours
        assert dtype.hasobject or refused_kind or nbytes > LIMIT or size != nbytes or overflow
        return
    assert dtype.kind in ARRAY_KINDS and nbytes <= LIMIT and size == nbytes
    assert arrays["a"].shape == shape and arrays["a"].dtype == dtype


@BOUNDED
@given(size=st.integers(0, 3 * LIMIT), limit=st.integers(0, 2 * LIMIT))
def test_read_bounded_returns_all_or_refuses(tmp_path: Path, size: int, limit: int) -> None:
    path = tmp_path / "f.bin"
    with path.open("wb") as fh:
        fh.truncate(size)  # sparse: the size is what matters, not the content
    try:
        data = read_bounded(path, limit, error=ConfigError)
    except ConfigError as err:
        assert size > limit and f"{limit}-byte limit" in str(err)
        return
    assert size <= limit and len(data) == size


def _tree(depth: int) -> st.SearchStrategy[Any]:
    leaves = st.one_of(st.integers(-10, 10), st.text("abc", max_size=3), st.booleans(),
                       st.none())
    return st.recursive(leaves, lambda inner: st.one_of(
        st.lists(inner, max_size=3), st.dictionaries(st.text("xyz", max_size=2), inner,
                                                     max_size=3)), max_leaves=depth)


def _depth(value: Any) -> int:
    if isinstance(value, dict):
        return 1 + max((_depth(v) for v in value.values()), default=0)
    if isinstance(value, list):
        return 1 + max((_depth(v) for v in value), default=0)
    return 1


@BOUNDED
@given(tree=_tree(40), wrap=st.integers(0, 40))
def test_parse_yaml_is_safe_load_within_the_depth_bound(tree: Any, wrap: int) -> None:
    for _ in range(wrap):
        tree = [tree]
    text = yaml.safe_dump(tree, default_flow_style=True, width=10**6)
    try:
        parsed = parse_yaml(text, "t.yaml")
    except ConfigError as err:
        assert _depth(tree) > MAX_YAML_DEPTH - 1 and "nested deeper" in str(err)
        return
    assert parsed == tree


@pytest.mark.parametrize("copies", [2, 10])
def test_alias_expansion_is_measured_not_performed(copies: int) -> None:
    levels = 6 if copies == 10 else 40
    text = "l0: &l0 [x]\n" + "".join(
        f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * copies)}]\n" for i in range(1, levels))
    expanded = sum(copies**i for i in range(levels))
    if expanded * 2 > 100_000:
        with pytest.raises(ConfigError, match="aliases are expanded"):
            parse_yaml(text, "t.yaml")
    else:
        assert len(parse_yaml(text, "t.yaml")) == levels


def _npz_of(arrays: dict[str, Any]) -> bytes:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


def test_npy_headers_read_as_numpy_reads_them() -> None:
    """load_npz parses numpy.save's header itself (fast path) and hands any other header to
    numpy's reader: same arrays either way, and a hostile header is still refused."""
    arrays = {"scalar": np.float64(2.5), "empty": np.zeros((0, 3)), "vec": np.arange(4),
              "fortran": np.asfortranarray(np.arange(6.0).reshape(2, 3)),
              "big_endian": np.arange(3, dtype=">f8"), "text": np.asarray(["a", "bcd"]),
              "flags": np.array([True, False]), "cube": np.ones((2, 1, 2), dtype=np.float32)}
    loaded = load_npz(_npz_of(arrays), "ok", error=BundleError)
    for key, value in arrays.items():
        got = loaded[key]
        assert got.dtype == np.asarray(value).dtype and got.shape == np.shape(value), key
        np.testing.assert_array_equal(got, value)
    assert loaded["fortran"].flags.f_contiguous and loaded["vec"].flags.writeable
    # another key order and spacing than numpy.save writes: numpy's reader decides
    text = "{'shape': (2,), 'descr': '<i8',  'fortran_order': False}"
    text += " " * (63 - len(text) - 10) + "\n"
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("odd.npy", b"\x93NUMPY\x01\x00" + len(text).to_bytes(2, "little")
                         + text.encode() + np.arange(2, dtype="<i8").tobytes())
    assert load_npz(out.getvalue(), "odd", error=BundleError)["odd"].tolist() == [0, 1]
    with pytest.raises(BundleError, match="holds Python objects"):
        load_npz(_npz_of({"o": np.array([{}], dtype=object)}), "objects", error=BundleError)
    for odd in (np.ones(2, dtype=complex), np.zeros(2, dtype="datetime64[s]"),
                np.zeros(2, dtype="S4"), np.zeros(2, dtype="V8")):
        with pytest.raises(BundleError, match=re.escape(f"entry 'x.npy' has dtype {odd.dtype};")):
            load_npz(_npz_of({"x": odd}), "odd", error=BundleError)


@pytest.mark.parametrize("text", [
    "{'shape': (2,\n",                                   # the tokenizer: EOF in a statement
    "{'shape': (2,), 'descr': '<i8', \x8a'fortran_order': False}\n",  # the parser: SyntaxError
    "{'shape': (2,), 'descr': '<i8', 'fortran_order': False, 'x': 1}\n",  # numpy: a key too many
    "{'descr': '<q9', 'fortran_order': False, 'shape': (2,), }\n",  # numpy.save's form: np.dtype
])
def test_a_damaged_npy_header_is_the_one_unreadable_error(text: str) -> None:
    # The fuzzer's case 353 (seed 4) of the bundle arrays: numpy's header reader tokenizes and
    # evaluates the text, and raised tokenize.TokenError / SyntaxError past load_npz.
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as archive:
        raw = text.encode("latin1")
        archive.writestr("bad.npy", b"\x93NUMPY\x01\x00" + len(raw).to_bytes(2, "little") + raw
                         + np.arange(2, dtype="<i8").tobytes())
    with pytest.raises(BundleError,
                       match=r"^bad\.npz: unreadable arrays \(unreadable \.npy header"):
        load_npz(out.getvalue(), "bad.npz", error=BundleError)


def _archive(compressed: bool) -> tuple[bytes, dict[str, np.ndarray]]:
    rng = np.random.default_rng(3)
    arrays: dict[str, np.ndarray] = {
        "a/x": rng.normal(size=(7, 5)), "b": np.arange(12, dtype=np.int64).reshape(3, 4),
        "f": np.asfortranarray(rng.normal(size=(4, 6)).astype(np.float32)),
        "empty": np.zeros((0, 3)), "scalar": np.asarray(2.5)}
    buffer = io.BytesIO()
    save: Any = np.savez_compressed if compressed else np.savez
    save(buffer, **arrays)
    return buffer.getvalue(), arrays


@pytest.mark.parametrize("compressed", [False, True])
def test_stored_and_deflated_archives_load_as_numpy_loads_them(compressed: bool) -> None:
    payload, arrays = _archive(compressed)
    with zipfile.ZipFile(io.BytesIO(payload)) as archive:
        kinds = {i.compress_type for i in archive.infolist()}
    assert kinds == {zipfile.ZIP_DEFLATED if compressed else zipfile.ZIP_STORED}
    loaded = load_npz(payload, "test.npz", error=BundleError)
    assert sorted(loaded) == sorted(arrays)
    for key, value in arrays.items():
        assert loaded[key].dtype == value.dtype and loaded[key].shape == value.shape
        assert np.array_equal(loaded[key], value)
        assert loaded[key].flags.writeable


@pytest.mark.parametrize("method", [zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED, zipfile.ZIP_BZIP2,
                                    zipfile.ZIP_LZMA])
def test_damaged_compressed_data_is_one_error_for_every_zip_method(method: int) -> None:
    # The fuzzer's case 352 (seed 0) of test_fuzz_dataset_and_bundle_arrays reached a deflate
    # stream whose damage zlib reports as zlib.error, which is not an OSError; every byte of
    # every entry's data is flipped in turn, so each decoder's own errors are reached.
    rng = np.random.default_rng(5)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=method) as archive:
        for name in ("a", "b"):
            with archive.open(f"{name}.npy", "w") as entry:
                np.lib.format.write_array(entry, rng.normal(size=(40, 8)))
    payload = buffer.getvalue()
    with zipfile.ZipFile(io.BytesIO(payload)) as archive:
        infos = archive.infolist()
    refused = 0
    for info in infos:
        at = info.header_offset
        name_length = int.from_bytes(payload[at + 26:at + 28], "little")
        extra_length = int.from_bytes(payload[at + 28:at + 30], "little")
        start = at + 30 + name_length + extra_length
        for i in range(start, start + info.compress_size):
            damaged = payload[:i] + bytes([payload[i] ^ 0x55]) + payload[i + 1:]
            try:
                load_npz(damaged, "test.npz", error=BundleError)
            except BundleError as err:
                assert str(err).startswith("test.npz: ") and "\n" not in str(err)
                refused += 1
    assert refused > 0  # some damage must be caught (the CRC catches what the decoder does not)


def test_a_damaged_stored_entry_is_refused_by_its_crc() -> None:
    payload, _ = _archive(False)
    with zipfile.ZipFile(io.BytesIO(payload)) as archive:
        info = archive.getinfo("b.npy")
    # the entry's last data byte, inside the stored data (not its header)
    at = payload.index(b"PK\x03\x04", info.header_offset)
    name_length = int.from_bytes(payload[at + 26:at + 28], "little")
    extra_length = int.from_bytes(payload[at + 28:at + 30], "little")
    last = at + 30 + name_length + extra_length + info.file_size - 1
    damaged = payload[:last] + bytes([payload[last] ^ 0xFF]) + payload[last + 1:]
    with pytest.raises(BundleError, match=r"test\.npz: unreadable arrays"):
        load_npz(damaged, "test.npz", error=BundleError)
