"""SDO server (CiA 301 7.2.4): expedited and segmented upload/download, aborts.

Transport-free: :meth:`SdoServer.handle` takes the 8 data bytes of one request (COB-ID 0x600 +
node) and returns the 8-byte response (0x580 + node) or None. Object access goes through two
callbacks that raise :class:`~drives.cia402.od.SdoAbort`:
``upload(index, subindex) -> bytes`` and ``download(index, subindex, data: bytes) -> None``.
Block transfers are not supported (abort 0x05040001, as many drives answer).
"""

from __future__ import annotations

import struct
from typing import Callable

from drives.cia402.od import SdoAbort
from stewart_hil import cia402

_HDR = struct.Struct("<BHB")          # command, index, subindex
_HDR_U32 = struct.Struct("<BHBI")     # command, index, subindex, data/size
_ZERO4 = b"\x00\x00\x00\x00"

Upload = Callable[[int, int], bytes]
Download = Callable[[int, int, bytes], None]
#: ``probe(index, subindex, size or None)``: early checks when a segmented download starts.


class SdoServer:
    """One SDO server channel. ``probe`` checks a segmented download at its start (object exists,
    writable, announced size fits); ``max_segmented`` bounds its size (out of memory)."""

    def __init__(self, upload: Upload, download: Download,
                 probe: Callable[[int, int, int | None], None] | None = None,
                 max_segmented: int = 4096) -> None:
        self._upload = upload
        self._download = download
        self._probe = probe
        self._max = max_segmented
        # the transfer in progress: "up" or "down" (None: idle), its object, data, toggle, size
        self._mode: str | None = None
        self._index = 0
        self._sub = 0
        self._buf = bytearray()
        self._data = b""
        self._toggle = 0
        self._size: int | None = None

    @property
    def busy(self) -> bool:
        return self._mode is not None

    def reset(self) -> None:
        self._mode = None
        self._buf = bytearray()
        self._data = b""

    def _abort(self, index: int, sub: int, code: int) -> bytes:
        self.reset()
        return _HDR_U32.pack(0x80, index, sub, code)

    def handle(self, data: bytes) -> bytes | None:
        """Process one 8-byte request; the response, or None (abort received: no answer)."""
        cmd = data[0]
        ccs = cmd >> 5
        if ccs == 4:                                  # abort from the client
            self.reset()
            return None
        if ccs == 1:
            return self._initiate_download(cmd, data)
        if ccs == 2:
            return self._initiate_upload(data)
        if ccs == 0:
            return self._download_segment(cmd, data)
        if ccs == 3:
            return self._upload_segment(cmd)
        # 5 block upload, 6 block download, 7 reserved
        _, index, sub = _HDR.unpack_from(data)
        return self._abort(index, sub, cia402.SDO_INVALID_COMMAND)

    # -- download (client writes) --------------------------------------------------------------

    def _initiate_download(self, cmd: int, data: bytes) -> bytes:
        _, index, sub = _HDR.unpack_from(data)
        self.reset()
        expedited = cmd & 0x02
        sized = cmd & 0x01
        try:
            if expedited:
                n = 4 - ((cmd >> 2) & 0x03) if sized else 4
                self._download(index, sub, bytes(data[4:4 + n]) if sized else _Unsized(data[4:8]))
                return _HDR_U32.pack(0x60, index, sub, 0)
            size = struct.unpack_from("<I", data, 4)[0] if sized else None
            if size is not None and size > self._max:
                raise SdoAbort(cia402.SDO_OUT_OF_MEMORY, f"{size} bytes")
            self._probe_download(index, sub, size)
        except SdoAbort as exc:
            return self._abort(index, sub, exc.code)
        self._mode, self._index, self._sub = "down", index, sub
        self._buf = bytearray()
        self._toggle = 0
        self._size = size
        return _HDR_U32.pack(0x60, index, sub, 0)

    def _probe_download(self, index: int, sub: int, size: int | None) -> None:
        """Early checks of a segmented download: the object exists, is writable, size fits."""
        if self._probe is not None:
            self._probe(index, sub, size)

    def _download_segment(self, cmd: int, data: bytes) -> bytes:
        if self._mode != "down":
            return self._abort(self._index, self._sub, cia402.SDO_INVALID_COMMAND)
        toggle = (cmd >> 4) & 1
        if toggle != self._toggle:
            return self._abort(self._index, self._sub, cia402.SDO_TOGGLE_BIT)
        n = 7 - ((cmd >> 1) & 0x07)
        self._buf += data[1:1 + n]
        if len(self._buf) > self._max:
            return self._abort(self._index, self._sub, cia402.SDO_OUT_OF_MEMORY)
        resp = bytes((0x20 | toggle << 4, 0, 0, 0, 0, 0, 0, 0))
        self._toggle ^= 1
        if cmd & 0x01:                                 # last segment
            index, sub, buf, size = self._index, self._sub, bytes(self._buf), self._size
            self.reset()
            try:
                if size is not None and len(buf) != size:
                    raise SdoAbort(cia402.SDO_WRONG_LENGTH,
                                   f"announced {size} bytes, received {len(buf)}")
                self._download(index, sub, buf)
            except SdoAbort as exc:
                return self._abort(index, sub, exc.code)
        return resp

    # -- upload (client reads) -----------------------------------------------------------------

    def _initiate_upload(self, data: bytes) -> bytes:
        _, index, sub = _HDR.unpack_from(data)
        self.reset()
        try:
            value = self._upload(index, sub)
        except SdoAbort as exc:
            return self._abort(index, sub, exc.code)
        n = len(value)
        if 0 < n <= 4:
            return _HDR.pack(0x43 | (4 - n) << 2, index, sub) + value + _ZERO4[:4 - n]
        self._mode, self._index, self._sub = "up", index, sub
        self._data = value
        self._toggle = 0
        return _HDR_U32.pack(0x41, index, sub, n)

    def _upload_segment(self, cmd: int) -> bytes:
        if self._mode != "up":
            return self._abort(self._index, self._sub, cia402.SDO_INVALID_COMMAND)
        toggle = (cmd >> 4) & 1
        if toggle != self._toggle:
            return self._abort(self._index, self._sub, cia402.SDO_TOGGLE_BIT)
        chunk = self._data[:7]
        self._data = self._data[7:]
        last = not self._data
        self._toggle ^= 1
        if last:
            self.reset()
        return (bytes((toggle << 4 | (7 - len(chunk)) << 1 | int(last),)) + chunk
                + b"\x00" * (7 - len(chunk)))


class _Unsized(bytes):
    """Expedited download without size indication: 4 data bytes, the object decides how many
    count (a numeric object takes its own size from the front)."""
