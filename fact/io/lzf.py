"""LZF decompression (liblzf's format), for PCL's ``DATA binary_compressed`` PCD files."""

from __future__ import annotations

MAX_RATIO = 88  # the most LZF expands: a 3-byte back reference makes 264 bytes; checked before allocating


def lzf_decompress(data: bytes, size: int) -> bytes:
    """The ``size`` bytes that ``data`` encodes; ValueError when it is corrupt or decodes to another size.

    Each control byte starts either a literal run (< 32: the next ctrl + 1 bytes) or a back reference
    (length from the top 3 bits, 7 meaning "add the next byte", plus 2; offset from the low 5 bits and
    the next byte, plus 1) into what was already decoded; references may overlap their own output.
    """
    if size > MAX_RATIO * len(data):
        raise ValueError(f"{len(data)} bytes cannot decode to {size}")
    out = bytearray(size)
    ip = op = 0
    n = len(data)
    while ip < n:
        ctrl = data[ip]
        ip += 1
        if ctrl < 32:
            run = ctrl + 1
            if ip + run > n or op + run > size:
                raise ValueError("literal run past the end")
            out[op : op + run] = data[ip : ip + run]
            ip += run
            op += run
            continue
        length = ctrl >> 5
        if length == 7:
            if ip >= n:
                raise ValueError("truncated back reference")
            length += data[ip]
            ip += 1
        if ip >= n:
            raise ValueError("truncated back reference")
        ref = op - ((ctrl & 0x1F) << 8) - data[ip] - 1
        ip += 1
        length += 2
        if ref < 0 or op + length > size:
            raise ValueError("back reference outside the output")
        if ref + length <= op:  # no overlap: one slice copy
            out[op : op + length] = out[ref : ref + length]
        else:  # overlapping: the pattern out[ref:op] repeats
            pattern = out[ref:op]
            out[op : op + length] = (pattern * (length // len(pattern) + 1))[:length]
        op += length
    if op != size:
        raise ValueError(f"decoded {op} bytes, the header says {size}")
    return bytes(out)
