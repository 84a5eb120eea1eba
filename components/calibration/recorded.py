"""Steers in MCAP recordings: written as the twin records tracker outputs, read back to calibrate.

A steer is two ``Pose`` channels (``{"stamp_ns", "x_mm".."qw"}``, the JSON Schema of
:func:`twin.core.messages.port_schema`), by default the topics the twin's trackers publish on:
:data:`BASE_TOPIC` (the 6DOF sensor behind the hinge) and :data:`TIP_TOPIC` (the 5DOF sensor on
the tip). Samples are paired by ``stamp_ns``; a stamp only one sensor has is dropped.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from components.calibration.steers import SteerRecord
from components.rotations import POSE_FIELDS
from twin.core.component import PortSpec
from twin.core.errors import TwinError
from twin.core.messages import encode_value, port_schema
from twin.recording.reader import open_recording
from twin.recording.recorder import Recorder, run_metadata

BASE_TOPIC = "base_tracker/measured_tip2em"
TIP_TOPIC = "tip_tracker/measured_tip2em"
POSE_PORT = PortSpec("measured_tip2em", POSE_FIELDS, "Pose", description="measured sensor pose")


class SteerRecordingError(TwinError):
    """A recording does not hold a usable steer."""


def write_steer(
    path: str | Path,
    record: SteerRecord,
    *,
    base_topic: str = BASE_TOPIC,
    tip_topic: str = TIP_TOPIC,
    seed: int = 0,
    extra: Mapping[str, str] | None = None,
) -> Path:
    """Write one steer's sensor samples to an MCAP file (base then tip sample at each stamp)."""
    metadata = run_metadata(
        scenario_name=f"calibration-{record.name}",
        scenario_text="",
        seed=seed,
        run_id=record.name,
        extra=extra,
    )
    path = Path(path)
    with Recorder(path, metadata=metadata) as recorder:
        schema = port_schema(POSE_PORT)
        base = recorder.add_channel(base_topic, "twin.Pose", schema)
        tip = recorder.add_channel(tip_topic, "twin.Pose", schema)
        for t_ns, base_pose, tip_pose in zip(
            record.times_ns.tolist(), record.base2em, record.tip2em, strict=True
        ):
            recorder.write(base, t_ns, encode_value(POSE_PORT, t_ns, base_pose))
            recorder.write(tip, t_ns, encode_value(POSE_PORT, t_ns, tip_pose))
    return path


def read_steer(
    path: str | Path, *, base_topic: str = BASE_TOPIC, tip_topic: str = TIP_TOPIC
) -> SteerRecord:
    """The steer recorded in an MCAP file (a recovered, unfinished file works too).

    Raises
    ------
    SteerRecordingError
        The two topics share fewer than two stamps.
    twin.recording.reader.RecordingError
        The file is not a recording or lacks a topic.
    """
    recording = open_recording(path)
    samples: dict[str, dict[int, list[float]]] = {base_topic: {}, tip_topic: {}}
    for topic, log_time_ns, message in recording.decoded_messages([base_topic, tip_topic]):
        stamp = int(message.get("stamp_ns", log_time_ns))
        samples[topic][stamp] = [float(message[f]) for f in POSE_FIELDS]
    stamps = sorted(set(samples[base_topic]) & set(samples[tip_topic]))
    if len(stamps) < 2:
        raise SteerRecordingError(
            f"{path}: expected samples of both {base_topic} and {tip_topic} at common stamps, "
            f"got {len(stamps)} common of {len(samples[base_topic])} and "
            f"{len(samples[tip_topic])}"
        )
    return SteerRecord(
        Path(path).stem,
        np.array(stamps, dtype=np.int64),
        np.array([samples[base_topic][s] for s in stamps]),
        np.array([samples[tip_topic][s] for s in stamps]),
    )
