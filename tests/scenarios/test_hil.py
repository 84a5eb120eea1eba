"""Hardware in the loop, end to end: emulated devices in their own processes, real drivers,
real FMUs, zenoh and MCAP; a lost device, bad messages on every input key, a replayed track."""

from __future__ import annotations

import json
import math
import os
import signal
import time
from pathlib import Path

import pytest
import zenoh

from twin.bus.lockstep import open_session
from twin.bus.security import BusSecurity
from twin.hardware.sources import SOURCES_METADATA
from twin.recording.reader import open_recording
from twin.runner.run import Runner, RunOptions, run_scenario
from twin.scenario.load import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SIM = ROOT / "scenarios" / "gelatin-6dof-smc.yaml"
HIL = ROOT / "scenarios" / "gelatin-6dof-smc-hil.yaml"
SHORT = {"target": {"insertion_mm": [40.0, 41.0]}}  # a 40 mm steer: 8 s of real time
TICK = 25_000_000


def local_copy(path: Path, tmp_path: Path, **replace: str) -> Path:
    """The scenario, with absolute FMU and calibration paths, written to tmp_path; ``replace``
    edits its text.

    Tests never assert wall-clock figures, so a copy of the HIL scenario is best effort."""
    text = path.read_text().replace("../fmus/build/", f"{ROOT}/fmus/build/")
    text = text.replace("../calibration/", f"{ROOT}/calibration/")
    text = text.replace("policy: hard_limit", "policy: best_effort")
    # a loaded CI machine can stall the emulator's frame loop past the 0.1 s stale-frame
    # watchdog; a killed device is caught by the serial error, not by this watchdog
    text = text.replace(
        "hardware: {emulate: true}", "hardware: {emulate: true, settings: {watchdog_s: 1.0}}"
    )
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    tmp_path.mkdir(parents=True, exist_ok=True)
    out = tmp_path / path.name
    out.write_text(text)
    return out


def test_hil_steer_against_the_emulated_aurora_matches_the_simulated_run(tmp_path):
    sim = run_scenario(SIM, RunOptions(seed=1, out_dir=tmp_path / "sim", overrides=SHORT))
    hil = run_scenario(
        local_copy(HIL, tmp_path), RunOptions(seed=1, out_dir=tmp_path / "hil", overrides=SHORT)
    )
    assert sim.status == hil.status == "completed"
    assert hil.reason == "stop.steer_finished"
    assert sim.targeting_error_mm < 1.0 and hil.targeting_error_mm < 1.0
    assert abs(hil.targeting_error_mm - sim.targeting_error_mm) < 0.5
    # real time: the run took at least its sim time (no wall-clock upper bound is asserted)
    assert hil.wall_time_s >= hil.sim_time_s
    assert hil.metrics["tracker.device_frames"] == hil.metrics["realtime.tracker.steps"]
    rec = open_recording(hil.mcap)
    assert rec.complete
    sources = rec.metadata[SOURCES_METADATA]
    assert sources["tracker"].startswith(
        "hardware: components.hardware.aurora:AuroraAdapter (emulated) on NDI Aurora on /dev/pts/"
    )
    assert sources["needle"].startswith("fmu: ")
    # every tracker step has its deadline record, with the same schedule as the samples
    steps = [t for _, t, _ in rec.decoded_messages(["realtime/tracker"])]
    samples = [m.log_time_ns for m in rec.messages(["tracker/measured_tip2em"])]
    assert steps == samples[-len(steps) :]
    statuses = [d for _, _, d in rec.decoded_messages(["tracker/status"])]
    assert all(s["dof"] == 6.0 for s in statuses)
    assert sum(s["visible"] for s in statuses) >= len(statuses) - 2
    print(
        f"\ntargeting error: simulated {sim.targeting_error_mm:.3f} mm, "
        f"hardware (emulated Aurora) {hil.targeting_error_mm:.3f} mm; hard deadline misses "
        f"{hil.metrics['realtime.hard_deadline_misses']:.0f}"
    )


FIELDS = {
    "target/target": ("x_mm", "y_mm", "z_mm"),
    "tracker/measured_tip2em": ("x_mm", "y_mm", "z_mm", "qx", "qy", "qz", "qw"),
    "controller/command": ("insertion_speed_mm_per_s", "rotation_speed_rad_per_s"),
}


def bad_values(fields: tuple[str, ...], stamp: int) -> list[bytes]:
    """Malformed, out-of-schema and non-finite variants of a port value message."""
    good = {"stamp_ns": stamp, **dict.fromkeys(fields, 1.0)}

    def with_(**change):
        return json.dumps({**good, **change}).encode()

    first = fields[0]
    return [
        b'{"stamp_ns": 0, "pad": "' + b"x" * 70_000 + b'"}',  # first: later ones flush it
        b"",
        b"not json",
        b"[1, 2, 3]",
        b'{"stamp_ns": 1',
        json.dumps({"stamp_ns": stamp}).encode(),  # fields missing
        with_(extra=1.0),
        with_(**{first: "1.0"}),
        with_(**{first: True}),
        with_(**{first: None}),
        with_(**{first: [1.0]}),
        with_(stamp_ns=-25),
        with_(stamp_ns=1.5),
        with_(**{first: float("nan")}),  # json.dumps writes NaN
        with_(**{first: float("inf")}),
        with_(**{first: -float("inf")}),
        with_(**{first: 1e999}),
    ]


class Fuzzer:
    """A zenoh session of its own on the run's bus that publishes bad messages. It holds the
    run's password (it connects as the run's devices do) but no service's key. It stays open
    until the test ends: closing a session right after a put may drop what is still queued."""

    def __init__(self):
        self.session = None

    def publish(self, bus, messages: dict[str, list[bytes]], attachment=None) -> int:
        if self.session is None:
            security = BusSecurity.from_mapping(bus.security.to_mapping())
            self.session, _ = open_session(listen=False, connect=[bus.endpoint], security=security)
        for key, payloads in messages.items():
            publisher = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK
            )
            for payload in payloads:
                publisher.put(payload, attachment=attachment)
        return sum(len(v) for v in messages.values())

    def close(self):
        if self.session is not None:
            self.session.close()


@pytest.fixture
def fuzzer():
    fuzzer = Fuzzer()
    yield fuzzer
    fuzzer.close()


def test_bad_messages_on_every_controller_key_are_dropped_and_counted(tmp_path, fuzzer):
    sim = local_copy(SIM, tmp_path, **{"duration: 30 s": "duration: 3 s"})
    # the controller behind the zenoh bus (on a thread): what faces a peer's messages
    bus = {"services": "thread"}
    reference = run_scenario(sim, RunOptions(seed=2, out_dir=tmp_path / "ref", **bus))
    sent: dict[str, int] = {}

    def fuzz(t_ns, runner):
        if t_ns < 1_500_000_000 or sent:
            return
        run = f"twin/{runner.run_id}"
        stamp = (t_ns // TICK + 1) * TICK
        ticks = {
            f"{run}/controller/@tick": [
                b"garbage",
                b'{"t_ns": "soon", "phase": "steer", "inputs": {}}',
                b'{"t_ns": -1, "phase": "steer", "inputs": {}}',
                json.dumps(
                    {"t_ns": stamp, "phase": "steer", "inputs": {"tip2em": [0.0] * 7}}
                ).encode(),
                b'{"stop": true}',
                b'{"t_ns": 1, "phase": 3, "inputs": {}}',
            ],
        }
        acks = {
            f"{run}/controller/@ack": [
                b"{",
                b'{"t_ns": "x", "outputs": {}, "events": [], "error": null}',
                json.dumps(
                    {"t_ns": stamp, "outputs": {"command": [9.0, 9.0]}, "events": [], "error": None}
                ).encode(),  # fmt: skip
                json.dumps(
                    {"t_ns": stamp, "outputs": {}, "events": [], "error": "forged"}
                ).encode(),
            ],
        }
        # the controller's outputs travel in its signed replies: values on its port keys are
        # forged whatever they hold
        values = {f"{run}/controller/command": bad_values(FIELDS["controller/command"], stamp)}
        bus = runner.master.bus
        sent["controller"] = fuzzer.publish(bus, ticks)
        sent["controller"] += fuzzer.publish(bus, ticks, attachment=b"\0" * 32)
        sent["master"] = fuzzer.publish(bus, acks) + fuzzer.publish(bus, acks, b"\0" * 32)
        sent["master values"] = fuzzer.publish(bus, values)

    fuzzed = run_scenario(
        sim, RunOptions(seed=2, out_dir=tmp_path / "fuzz", **bus), on_progress=fuzz
    )
    assert sent and fuzzed.status == reference.status == "completed"
    controller = {k: v for k, v in fuzzed.metrics.items() if k.startswith("controller.rejected")}
    assert controller == {
        "controller.rejected_messages": 12.0,
        "controller.rejected.unsigned": 6.0,
        "controller.rejected.bad_signature": 6.0,
    }
    master = {k: v for k, v in fuzzed.metrics.items() if k.startswith("bus.rejected")}
    assert master == {
        "bus.rejected_messages": sent["master"] + sent["master values"],
        "bus.rejected.unsigned": 4.0,
        "bus.rejected.bad_signature": 4.0,
        "bus.rejected.unexpected_key": float(sent["master values"]),
    }
    # nothing was forwarded: the run recorded exactly what the undisturbed run recorded
    same = [(m.topic, m.log_time_ns, m.payload) for m in open_recording(fuzzed.mcap).messages()]
    ref = [(m.topic, m.log_time_ns, m.payload) for m in open_recording(reference.mcap).messages()]
    assert same == ref


ROBOT = (
    "    parameters: {start_offset_needle_insertion: 0.0}",
    "    parameters: {start_offset_needle_insertion: 0.0, link_timeout_s: 0.5}\n"
    "    source: hardware\n"
    "    hardware:\n"
    "      adapter: components.hardware.transmission_gateway:TransmissionGateway\n"
    "      emulate: true\n"
    "      settings: {log_path: LOG, watchdog_s: 1.0}",
)


def read_log(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_killing_the_aurora_mid_run_aborts_holds_the_robot_and_keeps_the_recording(
    tmp_path, fuzzer
):
    log = tmp_path / "gateway.jsonl"
    scenario = local_copy(HIL, tmp_path, **{ROBOT[0]: ROBOT[1].replace("LOG", str(log))})
    events: dict[str, float] = {}
    fuzz_counts: dict[str, int] = {}

    def fuzz_then_kill(t_ns, runner):
        gateway = f"twin/{runner.run_id}/transmission/gw"
        if t_ns >= 1_000_000_000 and not fuzz_counts:
            setpoint = ("seq", "stamp_ns", "needle_insertion_mm", "needle_roll_rad")
            to_gateway = {
                f"{gateway}/setpoint": bad_values(setpoint, t_ns),
                f"{gateway}/hold": [b"hold!", b'{"reason": 3}', b'{"why": "x"}', b"{}"],
            }
            state = ("seq", "stamp_ns", "needle_insertion_mm", "needle_roll_rad", "homed")
            to_host = {f"{gateway}/state": bad_values(state, t_ns)}
            fuzz_counts["gateway"] = fuzzer.publish(runner.master.bus, to_gateway)
            fuzz_counts["host"] = fuzzer.publish(runner.master.bus, to_host)
        if t_ns >= 2_500_000_000 and "kill" not in events:
            os.kill(runner.hil.emulator_pids["tracker"], signal.SIGKILL)
            events["kill"] = time.perf_counter()

    runner = Runner(load_scenario(scenario, seed=1), RunOptions(out_dir=tmp_path), fuzz_then_kill)
    result = runner.run()
    assert "kill" in events and fuzz_counts, result.reason
    # the run aborts, with the reason
    assert result.status == "aborted"
    assert result.reason.startswith("tracker: lost the NDI Aurora on /dev/pts/")
    assert 2.5 <= result.sim_time_s < 3.5
    # bad messages on the transmission's keys were dropped and counted, on both ends
    assert result.metrics["transmission.gateway_rejected"] == fuzz_counts["gateway"]
    assert result.metrics["transmission.rejected_messages"] == fuzz_counts["host"]
    # no setpoint is applied after the loss is detected: the host sent none after detection,
    # the gateway applied none it had not been sent, and none after the hold reached it
    detected = runner.hil.adapters["tracker"].lost_at_perf_s
    assert detected <= runner.outcome.ended_perf_s
    gateway = runner.hil.adapters["transmission"]
    assert gateway.sent_at[-1] < detected
    records = read_log(log)
    holds = [i for i, r in enumerate(records) if "hold" in r]
    assert holds, "the gateway never held"
    hold = records[holds[0]]
    # the host's hold, or the gateway's own watchdog when a loaded machine stalled the host
    assert hold["hold"] in (result.reason, "no setpoint within link_timeout_s")
    applied = [r for r in records[: holds[0]] if "applied" in r]
    assert applied and not [r for r in records[holds[0] :] if "applied" in r]
    sent = result.metrics["transmission.setpoints_sent"]
    assert applied[-1]["applied"] <= sent
    # the transmission holds: after the hold every state reports holding at the last applied
    # setpoint, and the carriage settles there
    states = [r["state"] for r in records[holds[0] :] if "state" in r]
    assert states and all(s["holding"] == 1 and s["seq"] == applied[-1]["applied"] for s in states)
    settled = [s["needle_insertion_mm"] for s in states[-25:]]  # the last 100 ms
    assert max(settled) - min(settled) < 0.005
    assert abs(settled[-1] - applied[-1]["needle_insertion_mm"]) < 0.1
    # the recording holds everything up to the fault
    rec = open_recording(result.mcap)
    assert rec.complete and rec.metadata["twin.result"]["status"] == "aborted"
    end_ns = int(round(result.sim_time_s * 1e9))
    tracker = [m.log_time_ns for m in rec.messages(["tracker/measured_tip2em"])]
    assert tracker == list(range(0, end_ns, TICK))  # each 25 ms tick before the failing one
    setpoints = [m.log_time_ns for m in rec.messages(["setpoint/insertion_mm"])]
    assert setpoints[-1] >= end_ns - 4_000_000
    last = list(rec.decoded_messages(["events"]))[-1][2]
    assert last["name"] == "abort" and last["data"]["reason"] == result.reason
    latency_ms = (detected - events["kill"]) * 1e3
    hold_ms = (hold["at"] - detected) * 1e3
    assert latency_ms > 0 and math.isfinite(hold_ms)
    print(
        f"\ndetection latency {latency_ms:.1f} ms; hold reached the gateway {hold_ms:.1f} ms later"
    )


def test_a_replayed_tracker_track_drives_the_live_ekf_to_identical_outputs(tmp_path):
    short = {"duration: 30 s": "duration: 3 s"}  # homing, then 2 s of steering
    ekf = local_copy(ROOT / "scenarios" / "gelatin-5dof-ekf.yaml", tmp_path / "live", **short)
    original = run_scenario(ekf, RunOptions(seed=2, out_dir=tmp_path / "live"))
    tracker = "  tracker:\n    class: components.tracking:AuroraTracker\n    period: 25 ms\n"
    replayed = local_copy(
        ekf,
        tmp_path,
        **{tracker: tracker + f"    replay: {{path: {original.mcap}}}\n"},  # the one-line swap
    )
    again = run_scenario(replayed, RunOptions(seed=2, out_dir=tmp_path / "replay"))
    assert original.status == again.status == "completed"
    first, second = open_recording(original.mcap), open_recording(again.mcap)
    ekf_topics = [t for t in first.topics if t.startswith("ekf/")]
    assert ekf_topics
    live = list(first.messages(ekf_topics))
    assert len(live) > 200
    assert list(second.messages(ekf_topics)) == live
    # and everything downstream of it, the plant included
    assert list(second.messages()) == list(first.messages())
    assert second.metadata[SOURCES_METADATA]["tracker"] == f"replay: {original.mcap}"
    assert again.metrics["tracker.replayed_samples"] > 0
