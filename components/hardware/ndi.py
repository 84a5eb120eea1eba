"""The NDI serial command protocol (Aurora), the device side: what a real Aurora answers.

Only what :class:`sksurgerynditracker.nditracker.NDITracker` and its C library ``ndicapi`` send
to an Aurora is implemented: ``INIT``, ``VER``, ``COMM``, ``PHSR``, ``PINIT``, ``PENA``,
``TSTART``, ``TSTOP``, ``TX`` (reply mode ``0801``: transforms and status, all handles), ``BEEP``
and ``RESET``. Anything else is answered ``ERROR01`` (invalid command), as the device does.

Framing (NDI API guide; ``ndicapi``): a command is ASCII ``NAME:args`` followed by a CRC16 of
those characters as 4 hex digits and a carriage return; a reply is its text, its CRC16 and a
carriage return. The CRC is CRC-16/ARC (polynomial 0x8005, reflected, initial value 0): the
known pairs ``INIT:`` -> ``E3A5`` and ``OKAY`` -> ``A896`` pin it (a test checks them).

A ``TX`` transform is the quaternion ``q0 qx qy qz`` (scalar first) as four signed 6-character
fixed-point numbers scaled by 10^4, the position ``x y z`` in mm as three signed 7-character
numbers scaled by 10^2, and the RMS error in mm as a signed 6-character number scaled by 10^4;
then the port status and the frame number as 8 hex digits each. So a device report is quantised
to 1e-4 in the quaternion and 0.01 mm in position, as on the wire of a real Aurora.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

FIRMWARE_FREEZE_TAG = " AURORA Rev 008"
"""What ``VER:0`` reports; with this tag the driver asks for text ``TX`` replies, not ``BX``."""

PORT_HANDLE = 0x0A
"""The port handle of the one wired sensor (the first handle an Aurora hands out)."""

ERROR_INVALID_COMMAND = 0x01
ERROR_BAD_CRC = 0x04
ERROR_NOT_TRACKING = 0x0C

PORT_STATUS_ENABLED = 0x00000031  # occupied, initialized, enabled
PORT_STATUS_MISSING = 0x00000011  # occupied, initialized, not enabled


def crc16(data: bytes) -> int:
    """CRC-16/ARC of ``data``, the NDI serial protocol's checksum."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def frame_reply(text: str) -> bytes:
    """A reply on the wire: its text, its CRC as 4 hex digits, a carriage return."""
    data = text.encode("ascii")
    return data + f"{crc16(data):04X}".encode("ascii") + b"\r"


@dataclass(frozen=True)
class Measurement:
    """One sensor reading as the device reports it.

    ``quat_wxyz`` is the orientation, scalar first (the NDI order); ``position_mm`` in the field
    generator frame; ``rms_mm`` the RMS error indicator; ``visible`` False reports ``MISSING``.
    """

    quat_wxyz: tuple[float, float, float, float]
    position_mm: tuple[float, float, float]
    rms_mm: float
    visible: bool


def _fixed(value: float, scale: float, width: int) -> str:
    limit = 10 ** (width - 1) - 1
    number = max(-limit, min(limit, int(round(value * scale))))
    return f"{'+' if number >= 0 else '-'}{abs(number):0{width - 1}d}"


def encode_transform(measurement: Measurement) -> str:
    """The 51 characters of a ``TX`` transform, or ``MISSING``."""
    if not measurement.visible:
        return "MISSING"
    quat = "".join(_fixed(q, 1e4, 6) for q in measurement.quat_wxyz)
    position = "".join(_fixed(p, 1e2, 7) for p in measurement.position_mm)
    return quat + position + _fixed(measurement.rms_mm, 1e4, 6)


class AuroraProtocol:
    """The command interpreter of an emulated Aurora with one wired 5DOF/6DOF sensor.

    Parameters
    ----------
    latest : callable returning (Measurement, frame_number)
        The most recent completed frame of the device's own 40 Hz loop.
    """

    def __init__(self, latest: Callable[[], tuple[Measurement, int]]):
        self.latest = latest
        self.initialized_ports: set[int] = set()
        self.enabled_ports: set[int] = set()
        self.tracking = False
        self.commands = 0
        self.rejected = 0

    def handle(self, line: bytes) -> bytes:
        """Answer one command line (without its carriage return) with the framed reply."""
        self.commands += 1
        text = line.decode("ascii", errors="replace")
        name, sep, rest = text.partition(":")
        if not sep:
            name, _, rest = text.partition(" ")
        elif len(rest) >= 4:
            body, crc = text[:-4], text[-4:]
            try:
                good = int(crc, 16) == crc16(body.encode("ascii"))
            except ValueError:
                good = False
            if not good:
                return self._error(ERROR_BAD_CRC)
            rest = rest[:-4]
        handler = getattr(self, f"_cmd_{name.upper()}", None)
        if handler is None:
            return self._error(ERROR_INVALID_COMMAND)
        return frame_reply(handler(rest))

    def _error(self, code: int) -> bytes:
        self.rejected += 1
        return frame_reply(f"ERROR{code:02X}")

    def _cmd_INIT(self, _: str) -> str:
        self.tracking = False
        return "OKAY"

    def _cmd_RESET(self, _: str) -> str:
        self.tracking = False
        self.initialized_ports.clear()
        self.enabled_ports.clear()
        return "RESET"

    def _cmd_VER(self, _: str) -> str:
        return (
            "Aurora Control Unit (emulated by needle-twin)\n"
            f"Freeze Tag:{FIRMWARE_FREEZE_TAG}\n"
            "Characterization Date: 2026-01-01\n"
        )

    def _cmd_COMM(self, _: str) -> str:
        return "OKAY"

    def _cmd_BEEP(self, _: str) -> str:
        return "1"

    def _cmd_PHSR(self, rest: str) -> str:
        mode = rest.strip() or "00"
        if mode == "02":  # handles that need initialising
            handles = [PORT_HANDLE] if PORT_HANDLE not in self.initialized_ports else []
        elif mode == "03":  # initialised, not enabled
            handles = [h for h in self.initialized_ports if h not in self.enabled_ports]
        elif mode in ("00", "04"):
            handles = [PORT_HANDLE]
        else:  # "01": handles to free; nothing to free on a wired Aurora
            handles = []
        return f"{len(handles):02X}" + "".join(f"{h:02X}001" for h in handles)

    def _cmd_PINIT(self, rest: str) -> str:
        self.initialized_ports.add(int(rest[:2], 16))
        return "OKAY"

    def _cmd_PENA(self, rest: str) -> str:
        self.enabled_ports.add(int(rest[:2], 16))
        return "OKAY"

    def _cmd_TSTART(self, _: str) -> str:
        self.tracking = True
        return "OKAY"

    def _cmd_TSTOP(self, _: str) -> str:
        self.tracking = False
        return "OKAY"

    def _cmd_TX(self, _: str) -> str:
        if not self.tracking:
            self.rejected += 1
            return f"ERROR{ERROR_NOT_TRACKING:02X}"
        measurement, frame = self.latest()
        lines = []
        for handle in sorted(self.enabled_ports):
            status = PORT_STATUS_ENABLED if measurement.visible else PORT_STATUS_MISSING
            lines.append(
                f"{handle:02X}{encode_transform(measurement)}{status:08X}{frame & 0xFFFFFFFF:08X}"
            )
        return f"{len(lines):02X}" + "".join(f"{line}\n" for line in lines) + "0000"


def decode_fixed(text: str, scale: float) -> float:
    """Inverse of the fixed-point fields of :func:`encode_transform` (tests, diagnostics)."""
    return int(text) / scale if text.strip() else math.nan
