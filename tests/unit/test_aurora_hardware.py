"""The Aurora swap: the real driver (sksurgerynditracker over ndicapi) against the NDI emulator.

The emulator runs in a child process (ndicapi holds the GIL while it waits on the serial port,
as it would with a real Aurora) and serves a pseudo-terminal; the adapter opens it by its path.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal

import numpy as np
import pytest

from components.hardware.aurora import AuroraAdapter
from components.hardware.ndi import AuroraProtocol, Measurement, crc16, encode_transform
from twin.core.component import ComponentContext
from twin.core.errors import RunAborted
from twin.hardware.emulation import EmulatorSpec


def test_crc_and_wire_format_match_the_ndi_protocol():
    assert f"{crc16(b'INIT:'):04X}" == "E3A5"  # ndicapi's probe sends "INIT:E3A5\r"
    assert f"{crc16(b'OKAY'):04X}" == "A896"  # and expects "OKAYA896\r"
    assert f"{crc16(b'VER:0'):04X}" == "65EE"
    m = Measurement((0.70711, 0.0, -0.70711, 0.0), (12.346, -0.004, 250.0), 0.0577, True)
    assert encode_transform(m) == "+07071+00000-07071+00000+001235+000000+025000+00577"
    assert encode_transform(Measurement((1, 0, 0, 0), (0, 0, 0), 0, False)) == "MISSING"
    protocol = AuroraProtocol(lambda: (m, 7))
    assert (
        protocol.handle(b"TX:0801C19B") == b"ERROR0C" + f"{crc16(b'ERROR0C'):04X}".encode() + b"\r"
    )
    assert protocol.handle(b"TX:0801FFFF").startswith(b"ERROR04")  # bad CRC
    assert protocol.handle(b"NOPE:" + f"{crc16(b'NOPE:'):04X}".encode()).startswith(b"ERROR01")
    assert protocol.rejected == 3


class SharedTruth:
    """The truth an emulator reads, set by the test process through shared memory."""

    stopped = False

    def __init__(self, pose):
        self.pose = pose

    def latest(self, port):
        return 0, np.array(self.pose[:])


def _emulate(pose, queue, params):
    from components.hardware.aurora import run_emulator

    spec = EmulatorSpec("x", "run", "unused", "tracker", params=params, period_ns=25_000_000)
    run_emulator(spec, SharedTruth(pose), queue.put)


@pytest.fixture
def device():
    ctx = mp.get_context("fork")
    pose = ctx.Array("d", [1.0, 2.0, 30.0, 0.0, 0.0, 0.0, 1.0])
    queue = ctx.Queue()
    params = {"sensor": "6dof", "noise_std_mm": 0.0, "noise_std_deg": 0.0}
    child = ctx.Process(target=_emulate, args=(pose, queue, params), daemon=True)
    child.start()
    # a loaded CI machine can stall the child for a few hundred ms: no stale-frame false alarm
    settings = {**queue.get(timeout=20), "watchdog_s": 5.0}
    adapter = AuroraAdapter("tracker", 25_000_000, params, ComponentContext("tracker", 0))
    yield adapter, settings, pose, child
    adapter.terminate()
    if child.is_alive():
        child.kill()
    child.join(timeout=5)


def step_until_new_frame(adapter, t_ns, previous=None):
    import time

    for _ in range(200):
        out = adapter.step(t_ns, {})
        if previous is None or not np.array_equal(out["measured_tip2em"], previous):
            return out
        time.sleep(0.005)
    raise AssertionError("no new frame")


def test_the_real_driver_reads_the_emulated_needle_pose_rms_and_visibility(device):
    adapter, settings, pose, _ = device
    assert settings["serial_port"].startswith("/dev/pts/")
    adapter.connect(settings)
    assert adapter.device() == f"NDI Aurora on {settings['serial_port']}"
    first = step_until_new_frame(adapter, 0)
    np.testing.assert_allclose(first["measured_tip2em"], [1.0, 2.0, 30.0, 0, 0, 0, 1.0])
    np.testing.assert_allclose(first["axis"], [0.0, 0.0, 1.0])
    assert list(first["status"]) == [0.0, 1.0, 6.0]
    # a turn of 90 degrees about x, and a position that the wire rounds to 0.01 mm
    pose[:] = [10.004, -3.333, 55.5, np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)]
    moved = step_until_new_frame(adapter, 25_000_000, first["measured_tip2em"])
    np.testing.assert_allclose(moved["measured_tip2em"][:3], [10.0, -3.33, 55.5], atol=1e-9)
    np.testing.assert_allclose(
        moved["measured_tip2em"][3:], [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-4
    )
    np.testing.assert_allclose(moved["axis"], [0.0, -1.0, 0.0], atol=2e-4)
    # out of the 500 mm cube: MISSING on the wire, the last pose held, visible 0
    pose[:] = [400.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    for _ in range(200):
        hidden = adapter.step(50_000_000, {})
        if hidden["status"][1] == 0.0:
            break
    assert hidden["status"][1] == 0.0
    np.testing.assert_array_equal(hidden["measured_tip2em"], moved["measured_tip2em"])
    assert adapter.metrics()["device_missing"] >= 1.0


def test_a_killed_device_is_detected_by_the_next_step(device):
    adapter, settings, _, child = device
    adapter.connect(settings)
    adapter.step(0, {})
    os.kill(child.pid, signal.SIGKILL)
    child.join(timeout=5)
    with pytest.raises(RunAborted) as info:
        for _ in range(100):
            adapter.step(25_000_000, {})
    assert info.value.reason.startswith(
        f"tracker: lost the NDI Aurora on {settings['serial_port']}: "
    )
    assert np.isfinite(adapter.lost_at_perf_s)
