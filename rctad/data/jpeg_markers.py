"""A JPEG's marker structure, checked before decoding (ITU-T T.81, Annex B).

OpenCV's `imdecode` returns an image for a file whose scan data were overwritten in the middle: libjpeg
only prints "Corrupt JPEG data" on stderr and fills the damage with grey. This walk finds what such
damage leaves in the byte stream: after SOI, every segment is a marker FF xx with a 2-byte length that
stays inside the file; inside a scan (after SOS), a byte FF is followed only by 00 (stuffing), a restart
marker D0-D7, or the marker that ends the scan; the file ends with EOI. Damage that contains no FF byte
(e.g. a run of zeros) leaves the structure intact and is not found here: OpenCV gives no other signal.
Cost: one vectorised pass over the bytes (~0.1 ms for a 1600 x 900 JPEG).
"""
from __future__ import annotations

import numpy as np

SOI, EOI, SOS = 0xD8, 0xD9, 0xDA
_STANDALONE = {0x01, *range(0xD0, 0xD8)}   # TEM and RST0-7 carry no length


def marker_problem(data: np.ndarray) -> str | None:
    """None for a well-formed JPEG byte stream `data` (uint8), else what is wrong with it."""
    n = data.size
    if n < 4 or data[0] != 0xFF or data[1] != SOI:
        return "no JPEG start marker"
    ff = np.flatnonzero(data == 0xFF)   # every FF position, for the scans
    pos = 2
    while pos < n:
        if data[pos] != 0xFF:
            return f"byte {pos} is not a marker where one must start"
        while pos + 1 < n and data[pos + 1] == 0xFF:   # fill bytes before a marker
            pos += 1
        if pos + 1 >= n:
            return "it ends inside a marker"
        code = int(data[pos + 1])
        if code == EOI:
            return None
        if code in _STANDALONE:
            pos += 2
            continue
        if code < 0xC0 or pos + 3 >= n:
            return f"marker FF {code:02X} at byte {pos} is not a JPEG marker"
        end = pos + 2 + (int(data[pos + 2]) << 8 | int(data[pos + 3]))
        if end > n:
            return f"segment FF {code:02X} at byte {pos} runs past the end of the file"
        pos = _scan_end(data, ff, end) if code == SOS else end
        if pos < 0:
            return f"the scan starting near byte {end} holds a byte FF that is neither stuffing nor a marker"
    return "no JPEG end marker"


def _scan_end(data: np.ndarray, ff: np.ndarray, start: int) -> int:
    """Position of the marker that ends the entropy-coded scan beginning at `start`, or -1 when the scan
    holds an FF followed by a byte no scan may hold."""
    idx = ff[np.searchsorted(ff, start):]
    idx = idx[idx + 1 < data.size]
    nxt = data[idx + 1]
    inside = (nxt == 0x00) | ((nxt >= 0xD0) & (nxt <= 0xD7)) | (nxt == 0xFF)
    stop = np.flatnonzero(~inside)
    if stop.size == 0:
        return data.size   # ran to the end: reported as "no JPEG end marker"
    first = int(idx[stop[0]])
    code = int(data[first + 1])
    return first if code == EOI or code >= 0xC0 else -1
