"""Issue 15's attack on a steer's bus: other processes that know the endpoint put forged,
future-stamped controller commands, replies, ticks, a stop and error replies on it.

Three attackers, each a process of its own with plain zenoh (``tests/attack_bus.py``):

- another local user (``nobody``; needs root, else left out and said so): stopped by the private
  folder's mode, it cannot even connect;
- a process of this user without the run's password: stopped by the password, it cannot connect;
- a process of this user *with* the run's password (what a device emulator holds), but no
  service's key: it connects, hears the ticks and forges; every message is dropped by signature
  or key and counted in the recording.

In the default mode (services called directly) the controller is served as ``source: remote``,
the one way a default run has a bus with a service on it. Every attacked run records exactly
what an unattacked run with the same seed records.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import attack_bus  # noqa: E402

from twin.recording.reader import open_recording  # noqa: E402
from twin.runner.run import Runner, RunOptions  # noqa: E402
from twin.scenario.load import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SIM = ROOT / "scenarios" / "gelatin-6dof-smc.yaml"
ATTACK = Path(attack_bus.__file__)
CONTROLLER = "    class: components.controllers:SlidingModeController\n    period: 25 ms\n"
START_NS, BLOCK_NS = 500_000_000, 1_500_000_000


def steer(tmp_path: Path, remote: bool = False, bus: str = "") -> Path:
    """gelatin-6dof-smc for 3 s (homing, then steering), FMU paths made absolute."""
    text = SIM.read_text().replace("../fmus/build/", f"{ROOT}/fmus/build/")
    text = text.replace("duration: 30 s", "duration: 3 s")
    if remote:
        text = text.replace(CONTROLLER, CONTROLLER + "    source: remote\n")
    text += bus
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / "steer.yaml"
    path.write_text(text)
    return path


def messages(path: str) -> list[tuple[str, int, bytes]]:
    return [(m.topic, m.log_time_ns, m.payload) for m in open_recording(path).messages()]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> list[tuple[str, int, bytes]]:
    out = tmp_path_factory.mktemp("reference")
    runner = Runner(load_scenario(steer(out), seed=2), RunOptions(out_dir=out))
    result = runner.run()
    assert result.status == "completed", result.reason
    # a plain default run calls its services directly: it opens no bus at all to attack
    assert type(runner.master.bus).__name__ == "DirectBus"
    return messages(result.mcap)


class Attack:
    """The on_progress hook: starts the attackers at 0.5 s of sim time and waits until each is
    connected and listening (or has failed), lets the run go on while they listen, and at 1.5 s
    waits for their reports (the master pauses meanwhile, so every forged stamp is still in the
    future)."""

    def __init__(self, attackers: dict[str, list[str]]):
        self.attackers = attackers
        self.running: dict[str, subprocess.Popen[str]] = {}
        self.reports: dict[str, dict] = {}

    def __call__(self, t_ns: int, runner: Runner) -> None:
        if t_ns >= START_NS and not self.running:
            bus = runner.master.bus
            base = [str(ATTACK), bus.endpoint, "--run", runner.run_id, "--t-ns", str(BLOCK_NS)]
            for name, how in self.attackers.items():
                command = [*how, *base, "--abort"]
                if name == "this user, with the run's password":
                    command += ["--user", "twin", "--password-env", bus.security.password_env]
                process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
                self.running[name] = process
                assert process.stdout is not None
                first = process.stdout.readline()  # "ready" (connected), or its report
                if first.strip() != "ready":
                    self.reports[name] = json.loads(first)
        elif t_ns >= BLOCK_NS and self.running and len(self.reports) < len(self.running):
            for name, process in self.running.items():
                out, _ = process.communicate(timeout=60)
                if name not in self.reports:
                    self.reports[name] = json.loads(out)


def attackers() -> dict[str, list[str]]:
    found = {
        "this user, no password": [sys.executable],
        "this user, with the run's password": [sys.executable],
    }
    other, _ = attack_bus.as_another_user()
    if other is not None:
        found["another user (nobody)"] = other
    return found


@pytest.mark.parametrize("mode", ["default", "thread", "process"])
def test_nothing_forged_is_accepted_and_every_forged_message_is_counted(mode, reference, tmp_path):
    path = steer(tmp_path, remote=mode == "default")
    services = "inprocess" if mode == "default" else mode
    attack = Attack(attackers())
    result = Runner(
        load_scenario(path, seed=2), RunOptions(services=services, out_dir=tmp_path), attack
    ).run()
    assert result.status == "completed", result.reason
    reports = attack.reports
    assert set(reports) == set(attack.attackers)
    for name in ("this user, no password", "another user (nobody)"):
        if name in reports:
            assert reports[name]["connected"] is False
            assert reports[name]["error"].startswith("Unable to connect to any of")
    insider = reports["this user, with the run's password"]
    assert insider["connected"] and insider["heard"] > 0 and insider["run_id"] == result.run_id
    # 0 forged messages accepted: the recording is the unattacked one, byte for byte
    recorded = messages(result.mcap)
    assert recorded == reference
    commands = [
        d for _, _, d in open_recording(result.mcap).decoded_messages(["controller/command"])
    ]
    assert not [c for c in commands if c["insertion_speed_mm_per_s"] == attack_bus.FORGED_MM_PER_S]
    # every forged message dropped and counted, in the recording: the master counted what
    # it heard (replies, values on the controller's keys), the controller its ticks and stop
    counted = {
        k: float(v)
        for k, v in open_recording(result.mcap).metadata["twin.result"].items()
        if ".rejected" in k
    }
    rounds = attack_bus.ROUNDS
    per_round = len(attack_bus.forged("r", 0, abort=True))  # each sent unsigned and mis-signed
    assert insider["sent"] == 2 * rounds * per_round + 1  # and one stop
    assert counted == {
        "bus.rejected_messages": 2 * rounds * (per_round - 1),
        "bus.rejected.unsigned": rounds * (per_round - 2),
        "bus.rejected.bad_signature": rounds * (per_round - 2),
        "bus.rejected.unexpected_key": 2 * rounds,
        "controller.rejected_messages": 2 * rounds + 1,
        "controller.rejected.unsigned": rounds + 1,
        "controller.rejected.bad_signature": rounds,
    }
    assert (
        counted["bus.rejected_messages"] + counted["controller.rejected_messages"]
        == (insider["sent"])
    )
    connected = {name: report["connected"] for name, report in reports.items()}
    print(f"\n{mode}: connected {connected}; forged {insider['sent']}, accepted 0, all counted")


def test_on_a_public_loopback_bus_the_service_keys_still_stop_the_forgery(reference, tmp_path):
    """``bus: {listen: tcp/127.0.0.1:<port>}`` without auth: anyone local connects and hears
    the run (the docs say so), but nothing it forges is taken."""
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    path = steer(tmp_path, bus=f"bus: {{listen: tcp/127.0.0.1:{port}}}\n")
    attack = Attack({"this user, no password": [sys.executable]})
    result = Runner(
        load_scenario(path, seed=2), RunOptions(services="thread", out_dir=tmp_path), attack
    ).run()
    assert result.status == "completed", result.reason
    report = attack.reports["this user, no password"]
    assert report["connected"] and report["heard"] > 0
    assert messages(result.mcap) == reference
    rejected = (
        result.metrics["bus.rejected_messages"] + result.metrics["controller.rejected_messages"]
    )
    assert rejected == report["sent"]
