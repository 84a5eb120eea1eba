"""The NDI Aurora as hardware: an adapter over the real driver, and an emulator behind it.

:class:`AuroraAdapter` talks to the tracker through ``sksurgerynditracker`` (``NDITracker``, over
NDI's ``ndicapi`` C library), on a serial port as an Aurora is wired, and publishes exactly the
ports of the simulated :class:`~components.tracking.AuroraTracker`: the measured pose, the coil
axis and the status (RMS error, visibility, DOF).

:func:`run_emulator` is the device: a pseudo-terminal that answers the NDI serial commands the
driver sends (:mod:`components.hardware.ndi`), at 40 Hz with jitter, in its own process. It
measures the simulated needle (the truth, from the side channel) with the simulated tracker's own
error model, so a hardware run and a simulated run see the same noise model, rounded as the
device's wire format rounds it (0.01 mm, 1e-4 in the quaternion).
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from components.hardware.ndi import AuroraProtocol, Measurement
from components.rotations import POSE_IDENTITY, quat_canonical, quat_z_axis, split_pose
from components.tracking.aurora import SENSOR_DOF, AuroraTracker
from twin.core.component import ComponentContext, Interface
from twin.core.errors import RunAborted, TwinError
from twin.hardware.sources import HardwareAdapter

DEFAULT_WATCHDOG_S = 0.1
"""No new frame for this long (4 Aurora frames) and the tracker is lost."""


class AuroraAdapter(HardwareAdapter):
    """An NDI Aurora with one wired 5DOF or 6DOF sensor, through ``sksurgerynditracker``.

    Inputs
    ------
    true_tip2em : Pose
        Ignored by the device (a real tracker senses the real needle); an emulator gets it over
        the side channel.

    Outputs
    -------
    measured_tip2em : Pose (x_mm, y_mm, z_mm, qx, qy, qz, qw)
        The reported pose, ``qw >= 0``; held while the sensor is missing.
    axis : Axis (x, y, z)
        The reported orientation's z axis (the coil axis).
    status : TrackerStatus (rms_mm, visible, dof)
        The device's RMS error indicator (mm), 1 when the sensor is seen, and the sensor's DOF.

    Rate
    ----
    40 Hz (the scenario's period), one ``TX`` frame request per step.

    Parameters
    ----------
    The simulated tracker's (its ``sensor`` sets the reported DOF; the noise parameters describe
    the emulator's error model). Device settings (``hardware: {settings: ...}``, or given by the
    emulator): ``serial_port`` (``/dev/ttyUSB0``; when absent the driver probes the serial ports
    for an NDI device), ``watchdog_s`` (no new frame for this long: the device is lost, default
    0.1 s).

    Watchdog
    --------
    A step aborts the run, naming the port, when the driver reports a communication error (a
    closed or unplugged port) or when the frame number has not advanced for ``watchdog_s``.
    """

    ROLE = "sensor"
    INPUTS = AuroraTracker.INPUTS
    OUTPUTS = AuroraTracker.OUTPUTS
    PARAMETERS = AuroraTracker.PARAMETERS
    EMULATOR = "components.hardware.aurora:run_emulator"
    TRUTH_INPUTS = ("true_tip2em",)

    def __init__(self, name: str, period_ns: int, params: Mapping[str, Any], ctx: ComponentContext):
        super().__init__(name, period_ns, params, ctx)
        self.dof = SENSOR_DOF[self.params["sensor"]]
        self.tracker: Any = None
        self.port = ""
        self.watchdog_s = DEFAULT_WATCHDOG_S
        self._pose = np.array(POSE_IDENTITY)
        self._axis = np.array([0.0, 0.0, 1.0])
        self._rms = 0.0
        self._frame = -1.0
        self._frame_wall = 0.0
        self.frames = 0
        self.missing = 0
        self.lost_at_perf_s = float("nan")

    @classmethod
    def describe(cls, spec: Mapping[str, Any] | None = None) -> Interface:
        return Interface(cls.INPUTS, cls.OUTPUTS, cls.PARAMETERS, role=cls.ROLE)

    def device(self) -> str:
        return f"NDI Aurora on {self.port or '?'}"

    def connect(self, settings: Mapping[str, Any]) -> None:
        from sksurgerynditracker.nditracker import NDITracker

        port = settings.get("serial_port")
        if port is not None and (not isinstance(port, str) or not port):
            raise TwinError(
                f"{self.name}: expected hardware settings 'serial_port' to be a device path "
                f"(e.g. /dev/ttyUSB0), got {port!r}"
            )
        self.port = port or "the first serial port that answers"
        self.watchdog_s = float(settings.get("watchdog_s", DEFAULT_WATCHDOG_S))
        config: dict[str, Any] = {"tracker type": "aurora", "use quaternions": True}
        if port:
            config["serial port"] = port  # without it the driver probes the serial ports
        try:
            self.tracker = NDITracker(config)
            self.tracker.start_tracking()
        except (OSError, ValueError, KeyError) as exc:
            self.tracker = None
            raise TwinError(" ".join(str(exc).split())) from None
        self._frame_wall = time.perf_counter()

    def _lost(self, why: str) -> RunAborted:
        self.lost_at_perf_s = time.perf_counter()
        return RunAborted(f"{self.name}: lost the NDI Aurora on {self.port}: {why}")

    def step(self, t_ns: int, inputs: Mapping[str, np.ndarray]) -> Mapping[str, Sequence[float]]:
        import ndicapy

        if self.tracker is None:
            raise self._lost("not connected")
        try:
            _, _, frames, tracking, quality = self.tracker.get_frame()
        except OSError as exc:  # ndicapy raises on a port that fails mid-command
            raise self._lost(" ".join(str(exc).split())) from None
        error = ndicapy.ndiGetError(self.tracker._device)
        if error != ndicapy.NDI_OKAY:
            raise self._lost(ndicapy.ndiErrorString(error))
        now = time.perf_counter()
        frame = float(frames[0]) if frames else -1.0
        if frame != self._frame:
            self._frame, self._frame_wall = frame, now
        elif now - self._frame_wall > self.watchdog_s:
            raise self._lost(f"no new frame for {(now - self._frame_wall) * 1e3:.0f} ms")
        self.frames += 1
        row = np.asarray(tracking[0], dtype=float).reshape(-1) if tracking else np.full(7, np.nan)
        visible = bool(np.all(np.isfinite(row)))
        if visible:
            quat = np.array([row[1], row[2], row[3], row[0]])
            quat = quat_canonical(quat / np.linalg.norm(quat))
            self._pose = np.concatenate([row[4:7], quat])
            self._axis = quat_z_axis(quat)
            self._rms = float(quality[0])
        else:
            self.missing += 1
        outputs: dict[str, Any] = {
            "measured_tip2em": self._pose,
            "status": [self._rms, float(visible), float(self.dof)],
        }
        if self.dof != 3:
            outputs["axis"] = self._axis
        return outputs

    def metrics(self) -> dict[str, float]:
        return {"device_frames": float(self.frames), "device_missing": float(self.missing)}

    def terminate(self) -> None:
        tracker, self.tracker = self.tracker, None
        if tracker is None:
            return
        try:
            tracker.stop_tracking()
            tracker.close()
        except (OSError, ValueError):
            pass  # the device is already gone


class _FrameLoop(threading.Thread):
    """The emulated device's own 40 Hz measurement loop, with jitter, on the wall clock."""

    def __init__(self, spec: Any, truth: Any, rate_hz: float, jitter_s: float):
        super().__init__(name="aurora-frames", daemon=True)
        self.truth = truth
        self.period_s = 1.0 / rate_hz
        self.jitter_s = jitter_s
        self.model = AuroraTracker(
            spec.component, spec.period_ns, spec.params, ComponentContext(spec.component, spec.seed)
        )
        self.model.initialize(0)
        self.rng = np.random.default_rng(spec.seed + 1)
        self.lock = threading.Lock()
        self.latest = (Measurement((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, False), 0)
        self.stop = threading.Event()

    def run(self) -> None:
        start = time.perf_counter()
        n = 0
        while not self.stop.is_set() and not self.truth.stopped:
            n += 1
            due = start + n * self.period_s + self.rng.uniform(0.0, self.jitter_s)
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            stamp, pose = self.truth.latest("true_tip2em")
            if pose is None:
                measurement = Measurement((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, False)
            else:
                out = self.model.step(int(stamp), {"true_tip2em": pose})
                position, quat = split_pose(np.asarray(out["measured_tip2em"]))
                rms_mm, visible, _ = np.asarray(out["status"], dtype=float)
                measurement = Measurement(
                    (float(quat[3]), float(quat[0]), float(quat[1]), float(quat[2])),
                    (float(position[0]), float(position[1]), float(position[2])),
                    float(rms_mm),
                    bool(visible),
                )
            with self.lock:
                self.latest = (measurement, n)

    def frame(self) -> tuple[Measurement, int]:
        with self.lock:
            return self.latest


def run_emulator(spec: Any, truth: Any, ready: Callable[[Mapping[str, Any]], None]) -> None:
    """The emulated Aurora: serve the NDI serial protocol on a pseudo-terminal until stopped.

    Settings (``hardware: {settings: ...}``): ``frame_rate_hz`` (40), ``jitter_ms`` (2: each frame
    lands up to this late). Reports ``{"serial_port": <pty path>}`` when ready.
    """
    settings = dict(spec.settings)
    frames = _FrameLoop(
        spec,
        truth,
        float(settings.get("frame_rate_hz", 40.0)),
        float(settings.get("jitter_ms", 2.0)) / 1e3,
    )
    protocol = AuroraProtocol(frames.frame)
    master, slave = os.openpty()
    tty.setraw(slave)  # the device side of the line: no echo, no line discipline
    frames.start()
    ready({"serial_port": os.ttyname(slave)})
    pending = b""
    try:
        while not truth.stopped:
            readable, _, _ = select.select([master], [], [], 0.1)
            if not readable:
                continue
            pending += os.read(master, 4096)
            while b"\r" in pending:
                line, pending = pending.split(b"\r", 1)
                os.write(master, protocol.handle(line))
    finally:
        frames.stop.set()
        os.close(master)
        os.close(slave)
