"""A look at a compressed VTU file before meshio inflates it.

meshio inflates every compressed data array whole, trusting the sizes the file
declares, so a small file of zlib bombs takes gigabytes. Here every compressed
array's header is read (block count, block size, compressed block sizes), the
declared total is held against a limit, and every block is inflated once with a
bounded output size to check it really is no larger than declared. Only then may
meshio read the file; its memory use is then bounded by the limit.
"""

from __future__ import annotations

import base64
import binascii
import lzma
import re
import zlib
from xml.etree import ElementTree as ET

import numpy as np

__all__ = ["MAX_INFLATED_BYTES", "VtuBombError", "check_vtu_inflation"]

MAX_INFLATED_BYTES = 512 * 2**20
"""Most data a VTU may inflate to: far above a shell mesh of a million elements
(about 150 MB), far below what a 24 GB machine survives in meshio's copies."""

_HEADER_TYPES = {"UInt32": np.dtype("<u4"), "UInt64": np.dtype("<u8")}
_COMPRESSORS = ("vtkZLibDataCompressor", "vtkLZMADataCompressor")


class VtuBombError(ValueError):
    """The file declares, or its compressed blocks hold, more data than allowed."""


def _b64_chars(num_bytes: int) -> int:
    return -(-num_bytes // 3) * 4


def _decompressor(compressor: str):
    if compressor == "vtkZLibDataCompressor":
        return zlib.decompressobj()
    return lzma.LZMADecompressor()


class _Budget:
    def __init__(self, limit: int):
        self.limit = limit
        self.used = 0

    def take(self, num_bytes: int, what: str) -> None:
        self.used += num_bytes
        if self.used > self.limit:
            raise VtuBombError(
                f"{what} takes the data to inflate to {self.used:,} bytes, more than the limit of {self.limit:,}"
            )


def _check_blocks(blocks: bytes, sizes: list[int], block_size: int, last_size: int, compressor: str,
                  what: str) -> None:
    """Inflate each block with a bounded output: none may exceed its declared size."""
    start = 0
    for k, csize in enumerate(sizes):
        expected = last_size if (k == len(sizes) - 1 and last_size) else block_size
        inflater = _decompressor(compressor)
        try:
            out = inflater.decompress(blocks[start:start + csize], expected + 1)
        except (zlib.error, lzma.LZMAError):
            return  # corrupt rather than large: meshio's own error names it
        if len(out) > expected:
            raise VtuBombError(f"{what}: compressed block {k + 1} inflates beyond its declared {expected:,} bytes")
        start += csize


def _check_array(header_of, blocks_of, hdtype: np.dtype, compressor: str, budget: _Budget, what: str) -> int:
    """One compressed array. `header_of(n)` gives the first n header bytes,
    `blocks_of(offset, n)` n bytes of the compressed blocks. Returns the bytes the
    array occupies in the (decoded) data after its header."""
    item = hdtype.itemsize
    (num_blocks,) = np.frombuffer(header_of(item), hdtype, count=1)
    num_blocks = int(num_blocks)
    if num_blocks > 2**31:
        raise VtuBombError(f"{what} declares {num_blocks:,} compressed blocks")
    header = np.frombuffer(header_of((3 + num_blocks) * item), hdtype, count=3 + num_blocks)
    block_size, last_size = int(header[1]), int(header[2])
    sizes = [int(s) for s in header[3:]]
    declared = block_size * num_blocks if not last_size or not num_blocks else block_size * (num_blocks - 1) + last_size
    budget.take(declared, what)
    blocks = blocks_of((3 + num_blocks) * item, sum(sizes))
    _check_blocks(blocks, sizes, block_size, last_size, compressor, what)
    return sum(sizes)


def _array_name(da: ET.Element) -> str:
    return f"data array {da.get('Name') or da.get('type') or '?'}"


def _check_base64_array(text: str, hdtype: np.dtype, compressor: str, budget: _Budget, what: str) -> None:
    def header_of(n):
        return base64.b64decode(text[:_b64_chars(n)])[:n]

    def blocks_of(header_bytes, n):
        start = _b64_chars(header_bytes)
        return base64.b64decode(text[start:start + _b64_chars(n)])[:n]

    _check_array(header_of, blocks_of, hdtype, compressor, budget, what)


def check_vtu_inflation(path, limit: int = MAX_INFLATED_BYTES) -> None:
    """Raise VtuBombError if the VTU file at `path` would inflate to more than
    `limit` bytes; any other oddity is left for meshio to report."""
    with open(path, "rb") as fh:
        raw = fh.read()
    try:
        root = ET.fromstring(raw)
        appended_raw = None
    except ET.ParseError:
        root, appended_raw = _split_raw_appended(raw)
        if root is None:
            return
    compressor = root.get("compressor")
    if compressor not in _COMPRESSORS:
        return  # uncompressed data is no larger than the file
    hdtype = _HEADER_TYPES.get(root.get("header_type", "UInt32"))
    if hdtype is None:
        return
    if root.get("byte_order") == "BigEndian":
        hdtype = hdtype.newbyteorder(">")
    budget = _Budget(limit)
    try:
        if appended_raw is not None:
            _check_raw_appended(appended_raw, hdtype, compressor, budget)
            return
        appended = root.find(".//AppendedData")
        appended_text = appended.text.strip()[1:] if appended is not None and appended.text else ""
        for da in root.iter("DataArray"):
            fmt = da.get("format", "ascii")
            if fmt == "binary":
                _check_base64_array((da.text or "").strip(), hdtype, compressor, budget, _array_name(da))
            elif fmt == "appended" and (da.get("offset") or "").isdigit():
                _check_base64_array(appended_text[int(da.get("offset")):], hdtype, compressor, budget,
                                    _array_name(da))
    except VtuBombError:
        raise
    except (binascii.Error, ValueError):
        return  # undecodable: corrupt, not a bomb; meshio reports it


def _split_raw_appended(raw: bytes):
    """The XML part and the raw appended bytes of a VTU with raw appended data."""
    match = re.search(rb"<AppendedData[^>]*>", raw)
    stop = raw.rfind(b"</AppendedData>")
    if match is None or stop < match.end():
        return None, None
    data = raw[match.end():stop]
    underscore = data.find(b"_")
    if underscore < 0:
        return None, None
    try:
        root = ET.fromstring(raw[:match.end()] + raw[stop:])
    except ET.ParseError:
        return None, None
    return root, data[underscore + 1:]


def _check_raw_appended(data: bytes, hdtype: np.dtype, compressor: str, budget: _Budget) -> None:
    offset = 0
    k = 0
    while offset + hdtype.itemsize <= len(data):
        k += 1

        def header_of(n, at=offset):
            return data[at:at + n]

        def blocks_of(header_bytes, n, at=offset):
            return data[at + header_bytes:at + header_bytes + n]

        (num_blocks,) = np.frombuffer(data[offset:offset + hdtype.itemsize], hdtype, count=1)
        if (3 + int(num_blocks)) * hdtype.itemsize > len(data) - offset:
            return  # not a header: trailing bytes or corrupt
        used = _check_array(header_of, blocks_of, hdtype, compressor, budget, f"appended array {k}")
        offset += (3 + int(num_blocks)) * hdtype.itemsize + used
