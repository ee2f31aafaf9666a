"""Virtual I2C buses for register-level devices: CircuitPython's ``busio.I2C`` and
``smbus2.SMBus``, so that drivers written for either can talk to the twin unchanged.

Both adapters hang the same kind of target on the bus (an :class:`I2CTarget`, e.g.
:class:`~sim_core.chip.mpu6050_device.Mpu6050Device`); a device object holds all the
state, so one device may be attached to a ``VirtualI2C`` and a ``VirtualSMBus`` at once.
Each adapter call is one bus transaction (``i2c_transfer``): the device catches up with
its clock when the transaction starts and does not change while it runs.

Absent addresses raise ``OSError`` as the real stacks do: errno 19 (ENODEV) from
``VirtualI2C`` like CircuitPython, errno 121 (EREMOTEIO) from ``VirtualSMBus`` like
Linux i2c-dev.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Iterable, Iterator, Sequence
from types import TracebackType
from typing import Protocol, runtime_checkable

Buffer = bytes | bytearray | memoryview

I2C_SMBUS_BLOCK_MAX = 32  # Linux: the largest SMBus / I2C block transfer
I2C_M_RD = 0x0001  # i2c_msg flag: read


@runtime_checkable
class I2CTarget(Protocol):
    """A device on the bus: its 7-bit address and one transaction at a time."""

    address: int

    def i2c_transfer(self, segments: Sequence[Buffer | int]) -> list[bytes]:
        """Run one transaction: a buffer segment is a write, an int a read of that many
        bytes; repeated START between segments. Returns the reads' bytes in order."""
        ...


def _bytes_view(buffer: object, name: str) -> memoryview:
    """A flat byte view of ``buffer`` (bytes, bytearray, memoryview, array ...)."""
    try:
        mv = memoryview(buffer)  # type: ignore[arg-type]
    except TypeError:
        raise TypeError(f"{name} must be a bytes-like object, got {type(buffer).__name__}") from None
    if mv.format != "B" or mv.ndim != 1:
        mv = mv.cast("B")
    return mv


def _window(mv: memoryview, start: int, end: int | None, name: str) -> memoryview:
    n = len(mv)
    stop = n if end is None else end
    if not (0 <= start <= n and 0 <= stop <= n):
        raise ValueError(f"{name}: start/end must lie in 0..{n}, got start={start}, end={end}")
    return mv[start:max(start, stop)]


def _check_address(address: int) -> int:
    if isinstance(address, bool) or not isinstance(address, int) or not 0 <= address <= 0x7F:
        raise ValueError(f"address must be a 7-bit I2C address (0..0x7F), got {address!r}")
    return address


class _Targets:
    """The devices hung on one bus, by address."""

    def __init__(self, devices: Iterable[I2CTarget]) -> None:
        self.by_address: dict[int, I2CTarget] = {}
        for d in devices:
            self.attach(d)

    def attach(self, device: I2CTarget) -> None:
        a = _check_address(device.address)
        if a in self.by_address:
            raise ValueError(f"address 0x{a:02x} is taken on this bus")
        self.by_address[a] = device

    def detach(self, address: int) -> None:
        self.by_address.pop(address, None)

    def get(self, address: int, err: int) -> I2CTarget:
        d = self.by_address.get(_check_address(address))
        if d is None:
            raise OSError(err, f"{os.strerror(err)} (no device at 0x{address:02x})")
        return d


class VirtualI2C:
    """CircuitPython ``busio.I2C`` over virtual devices.

    As in CircuitPython, transfers need the lock (``try_lock``; ``RuntimeError`` without it)
    and a deinitialised bus raises ``ValueError``. Buffers: bytes, bytearray, memoryview
    (any flat buffer) with ``start``/``end`` windows; reads need a writable buffer.
    ``writeto`` of zero bytes is an address probe. ``share_with``: the same wires as
    another virtual bus (its devices, and those attached later, on both).
    """

    def __init__(
        self,
        *devices: I2CTarget,
        frequency: int = 100_000,
        share_with: VirtualI2C | VirtualSMBus | None = None,
    ) -> None:
        self.frequency = frequency
        self._targets: _Targets = _Targets(devices) if share_with is None else share_with._targets
        if share_with is not None:
            for d in devices:
                self._targets.attach(d)
        self._locked = False
        self._deinited = False

    def attach(self, device: I2CTarget) -> None:
        self._targets.attach(device)

    def detach(self, address: int) -> None:
        self._targets.detach(address)

    @property
    def devices(self) -> dict[int, I2CTarget]:
        return dict(self._targets.by_address)

    def _check(self) -> None:
        if self._deinited:
            raise ValueError("Object has been deinitialized and can no longer be used. Create a new object.")
        if not self._locked:
            raise RuntimeError("Function requires lock")

    def try_lock(self) -> bool:
        if self._deinited:
            raise ValueError("Object has been deinitialized and can no longer be used. Create a new object.")
        if self._locked:
            return False
        self._locked = True
        return True

    def unlock(self) -> None:
        self._locked = False

    def scan(self) -> list[int]:
        """Addresses that acknowledge a zero-length write."""
        self._check()
        found = []
        for a, d in sorted(self._targets.by_address.items()):
            d.i2c_transfer([b""])
            found.append(a)
        return found

    def writeto(self, address: int, buffer: Buffer, *, start: int = 0, end: int | None = None) -> None:
        self._check()
        out = bytes(_window(_bytes_view(buffer, "buffer"), start, end, "buffer"))
        self._targets.get(address, errno.ENODEV).i2c_transfer([out])

    def readfrom_into(self, address: int, buffer: Buffer, *, start: int = 0, end: int | None = None) -> None:
        self._check()
        dst = _window(_bytes_view(buffer, "buffer"), start, end, "buffer")
        if dst.readonly:
            raise TypeError("buffer must be writable (bytearray or a writable memoryview)")
        data = self._targets.get(address, errno.ENODEV).i2c_transfer([len(dst)])[0]
        dst[:] = data

    def writeto_then_readfrom(
        self,
        address: int,
        buffer_out: Buffer,
        buffer_in: Buffer,
        *,
        out_start: int = 0,
        out_end: int | None = None,
        in_start: int = 0,
        in_end: int | None = None,
    ) -> None:
        """Write, repeated START, read: one transaction. ``buffer_out`` and ``buffer_in``
        may be the same buffer (the out bytes are taken before the read lands)."""
        self._check()
        out = bytes(_window(_bytes_view(buffer_out, "buffer_out"), out_start, out_end, "buffer_out"))
        dst = _window(_bytes_view(buffer_in, "buffer_in"), in_start, in_end, "buffer_in")
        if dst.readonly:
            raise TypeError("buffer_in must be writable (bytearray or a writable memoryview)")
        data = self._targets.get(address, errno.ENODEV).i2c_transfer([out, len(dst)])[0]
        dst[:] = data

    def deinit(self) -> None:
        self._deinited = True
        self._locked = False

    def __enter__(self) -> VirtualI2C:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.deinit()


class i2c_msg:  # smbus2's name
    """One message of an ``i2c_rdwr`` transaction, like ``smbus2.i2c_msg``."""

    def __init__(self, addr: int, flags: int, buf: bytearray) -> None:
        self.addr = addr
        self.flags = flags
        self.buf = buf

    @property
    def len(self) -> int:
        return len(self.buf)

    @staticmethod
    def read(address: int, length: int) -> i2c_msg:
        if length < 0:
            raise ValueError(f"length must be >= 0, got {length}")
        return i2c_msg(_check_address(address), I2C_M_RD, bytearray(length))

    @staticmethod
    def write(address: int, buf: str | Buffer | Iterable[int]) -> i2c_msg:
        data = bytes(map(ord, buf)) if isinstance(buf, str) else bytes(buf)
        return i2c_msg(_check_address(address), 0, bytearray(data))

    def __iter__(self) -> Iterator[int]:
        return iter(self.buf)

    def __len__(self) -> int:
        return len(self.buf)

    def __bytes__(self) -> bytes:
        return bytes(self.buf)

    def __repr__(self) -> str:
        kind = "read" if self.flags & I2C_M_RD else "write"
        return f"i2c_msg({kind}, addr=0x{self.addr:02x}, len={self.len})"


class VirtualSMBus:
    """``smbus2.SMBus`` (and python-smbus ``smbus.SMBus``) over virtual devices.

    SMBus words are little-endian on the wire: ``read_word_data`` returns
    ``first_byte | second_byte << 8``. The MPU-6050 sends the high byte first (big-endian
    registers), so MPU drivers byte-swap the word (or read a 2-byte block). Values are
    truncated to 8/16 bits like smbus2's ctypes fields; ``force`` is accepted and ignored.
    As with smbus2, ``SMBus()`` without a bus number is not open until ``open(bus)``.
    ``share_with``: the same wires as another virtual bus (its devices, and those attached
    later, on both).
    """

    def __init__(
        self,
        bus: int | str | None = None,
        force: bool = False,
        *,
        devices: Iterable[I2CTarget] = (),
        share_with: VirtualI2C | VirtualSMBus | None = None,
    ) -> None:
        self.force = force
        self.bus: int | str | None = None
        self._targets: _Targets = _Targets(devices) if share_with is None else share_with._targets
        if share_with is not None:
            for d in devices:
                self._targets.attach(d)
        if bus is not None:
            self.open(bus)

    def attach(self, device: I2CTarget) -> None:
        self._targets.attach(device)

    @property
    def devices(self) -> dict[int, I2CTarget]:
        return dict(self._targets.by_address)

    def open(self, bus: int | str) -> None:
        self.bus = bus

    def close(self) -> None:
        self.bus = None

    def __enter__(self) -> VirtualSMBus:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _xfer(self, address: int, segments: Sequence[Buffer | int]) -> list[bytes]:
        if self.bus is None:
            raise OSError(errno.EBADF, "the bus is not open")
        return self._targets.get(address, errno.EREMOTEIO).i2c_transfer(segments)

    def write_quick(self, i2c_addr: int, force: bool | None = None) -> None:
        self._xfer(i2c_addr, [b""])

    def read_byte(self, i2c_addr: int, force: bool | None = None) -> int:
        return self._xfer(i2c_addr, [1])[0][0]

    def write_byte(self, i2c_addr: int, value: int, force: bool | None = None) -> None:
        self._xfer(i2c_addr, [bytes([value & 0xFF])])

    def read_byte_data(self, i2c_addr: int, register: int, force: bool | None = None) -> int:
        return self._xfer(i2c_addr, [bytes([register & 0xFF]), 1])[0][0]

    def write_byte_data(self, i2c_addr: int, register: int, value: int, force: bool | None = None) -> None:
        self._xfer(i2c_addr, [bytes([register & 0xFF, value & 0xFF])])

    def read_word_data(self, i2c_addr: int, register: int, force: bool | None = None) -> int:
        """SMBus read word: little-endian (an MPU register pair comes back byte-swapped)."""
        return int.from_bytes(self._xfer(i2c_addr, [bytes([register & 0xFF]), 2])[0], "little")

    def write_word_data(self, i2c_addr: int, register: int, value: int, force: bool | None = None) -> None:
        """SMBus write word: low byte first on the wire."""
        self._xfer(i2c_addr, [bytes([register & 0xFF]) + (value & 0xFFFF).to_bytes(2, "little")])

    def process_call(self, i2c_addr: int, register: int, value: int, force: bool | None = None) -> int:
        """Write a word, repeated START, read a word (both little-endian)."""
        out = bytes([register & 0xFF]) + (value & 0xFFFF).to_bytes(2, "little")
        return int.from_bytes(self._xfer(i2c_addr, [out, 2])[0], "little")

    def read_i2c_block_data(
        self, i2c_addr: int, register: int, length: int = I2C_SMBUS_BLOCK_MAX, force: bool | None = None
    ) -> list[int]:
        """Write the register, repeated START, read ``length`` (<= 32) bytes."""
        if length > I2C_SMBUS_BLOCK_MAX:
            raise ValueError(f"Desired block length over {I2C_SMBUS_BLOCK_MAX} bytes")
        return list(self._xfer(i2c_addr, [bytes([register & 0xFF]), max(0, length)])[0])

    def write_i2c_block_data(
        self, i2c_addr: int, register: int, data: Sequence[int] | Buffer, force: bool | None = None
    ) -> None:
        payload = bytes(v & 0xFF for v in data)
        if len(payload) > I2C_SMBUS_BLOCK_MAX:
            raise ValueError(f"Data length cannot exceed {I2C_SMBUS_BLOCK_MAX} bytes")
        self._xfer(i2c_addr, [bytes([register & 0xFF]) + payload])

    def i2c_rdwr(self, *i2c_msgs: i2c_msg) -> None:
        """Combined transaction (repeated STARTs): consecutive messages to one address are
        one transaction of that device; reads fill the messages' ``buf``."""
        groups: list[list[i2c_msg]] = []
        for m in i2c_msgs:
            if groups and groups[-1][0].addr == m.addr:
                groups[-1].append(m)
            else:
                groups.append([m])
        for group in groups:
            segs: list[Buffer | int] = [m.len if m.flags & I2C_M_RD else bytes(m.buf) for m in group]
            reads = iter(self._xfer(group[0].addr, segs))
            for m in group:
                if m.flags & I2C_M_RD:
                    m.buf[:] = next(reads)
