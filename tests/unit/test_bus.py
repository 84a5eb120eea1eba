"""The lock-step bus, over real loopback zenoh sessions: services in threads and in processes."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import attack_bus  # noqa: E402
import helpers_bus  # noqa: E402

from twin.bus.lockstep import (  # noqa: E402
    BusMaster,
    new_run_id,
    open_session,
    signature,
    signing_prefix,
    source_key,
)
from twin.bus.security import BusSecurity  # noqa: E402
from twin.bus.service_host import (  # noqa: E402
    ServiceSpec,
    spawn_service_process,
    start_service_thread,
)
from twin.cli import main as twin_main  # noqa: E402
from twin.core.component import PortSpec  # noqa: E402
from twin.core.errors import BusError  # noqa: E402
from twin.core.messages import encode_json  # noqa: E402

X = PortSpec("x", ("x",))
DOUBLER = "helpers_bus:Doubler"
ALIVE_S = 20.0
DEADLINE_S = 5.0


@pytest.fixture
def master():
    bus = BusMaster(new_run_id())
    yield bus
    bus.close()


def spec_for(
    bus: BusMaster, name: str, class_path: str = DOUBLER, sources: dict | None = None
) -> ServiceSpec:
    """Register service ``name`` (inputs from ``sources``: input -> (component, port)) and
    return the spec its host needs, key included."""
    if sources is None:
        sources = {"x": ("src", "x")} if class_path == DOUBLER else {}
    key = bus.register_service(name, interface_of(class_path), sources)
    return ServiceSpec(
        run_id=bus.run_id,
        endpoint=bus.endpoint,
        name=name,
        class_path=class_path,
        params={"gain": 2.0} if class_path == DOUBLER else {},
        period_ns=25_000_000,
        seed=7,
        inputs={port: source_key(bus.run_id, *src) for port, src in sources.items()},
        security=bus.security.to_mapping(),
        key=key,
    )


def interface_of(class_path: str):
    return getattr(helpers_bus, class_path.partition(":")[2]).describe()


def start(bus: BusMaster, spec: ServiceSpec, host: str, tmp_path: Path | None = None):
    if host == "thread":
        handle = start_service_thread(spec)
    else:
        assert tmp_path is not None
        handle = spawn_service_process(spec, log=tmp_path / f"{spec.name}.log")
    bus.wait_alive([spec.name], timeout_s=ALIVE_S)
    return handle


def lock_step(bus: BusMaster, name: str, xs: list[float]) -> tuple[list[np.ndarray], list]:
    outputs, events = [], []
    for n, x in enumerate(xs):
        t_ns = n * 25_000_000
        bus.publish("src", X, t_ns, np.array([x]))
        bus.tick(name, t_ns, "steer", {"x": t_ns})
        out, ev = bus.wait(name, t_ns, DEADLINE_S)
        outputs.append(np.concatenate([out["y"], out["noise"]]))
        events += ev
    return outputs, events


XS = [0.1 * n - 0.5 for n in range(12)]


def run_lock_step(host: str, tmp_path: Path) -> tuple[list[np.ndarray], list, dict]:
    with BusMaster(new_run_id()) as bus:
        handle = start(bus, spec_for(bus, "doubler"), host, tmp_path)
        try:
            outputs, events = lock_step(bus, "doubler", XS)
            metrics = bus.stop("doubler", timeout_s=DEADLINE_S)
        finally:
            if host == "process":
                handle.wait(timeout=DEADLINE_S)
        return outputs, events, metrics


def test_lock_step_in_a_thread_and_in_a_process_gives_identical_outputs(tmp_path):
    in_thread = run_lock_step("thread", tmp_path)
    in_process = run_lock_step("process", tmp_path)

    outputs, events, metrics = in_thread
    assert [o[0] for o in outputs] == [2.0 * x for x in XS]
    assert np.array_equal(np.array(outputs), np.array(in_process[0]))
    assert events == in_process[1]
    assert events[0] == ("negative", {"x": -0.5})
    assert metrics == in_process[2] == {"steps": float(len(XS))}


def test_an_input_never_published_uses_the_ports_initial_value(master):
    start(master, spec_for(master, "doubler"), "thread")
    master.tick("doubler", 0, "steer", {"x": None})
    outputs, _ = master.wait("doubler", 0, DEADLINE_S)
    assert outputs["y"].tolist() == [1.0]


def test_a_chain_inside_one_instant_waits_for_the_upstream_output(master):
    start(master, spec_for(master, "a"), "thread")
    start(master, spec_for(master, "b", "helpers_bus:AddOne", {"y": ("a", "y")}), "thread")
    t_ns = 1_225_000_000
    master.publish("src", X, t_ns, np.array([3.0]))
    master.tick("b", t_ns, "steer", {"y": t_ns})
    with pytest.raises(BusError, match="service 'b' missed its 0.2 s deadline at t=1.225 s"):
        master.wait("b", t_ns, 0.2)

    master.tick("a", t_ns, "steer", {"x": t_ns})
    assert master.wait("a", t_ns, DEADLINE_S)[0]["y"].tolist() == [6.0]
    assert master.wait("b", t_ns, DEADLINE_S)[0]["z"].tolist() == [7.0]


def test_a_missed_deadline_names_the_service_and_the_sim_time(master):
    start(master, spec_for(master, "controller"), "thread")
    master.tick("controller", 1_225_000_000, "steer", {"x": 1_000_000_000})
    with pytest.raises(BusError) as info:
        master.wait("controller", 1_225_000_000, 0.3)
    assert str(info.value) == "service 'controller' missed its 0.3 s deadline at t=1.225 s"
    assert master.stop("controller", timeout_s=DEADLINE_S) == {"steps": 0.0}


def test_a_killed_service_process_is_reported_lost(master, tmp_path):
    proc = start(master, spec_for(master, "controller"), "process", tmp_path)
    try:
        master.tick("controller", 50_000_000, "steer", {"x": 25_000_000})
        proc.send_signal(signal.SIGKILL)
        with pytest.raises(BusError) as info:
            master.wait("controller", 50_000_000, 30.0)
        assert str(info.value) == (
            "service 'controller' lost (liveliness token dropped) at t=0.05 s"
        )
    finally:
        proc.kill()
        proc.wait(timeout=DEADLINE_S)


def test_an_exception_in_a_step_surfaces_with_its_message(master):
    start(master, spec_for(master, "doubler"), "thread")
    master.publish("src", X, 0, np.array([13.0]))
    master.tick("doubler", 0, "steer", {"x": 0})
    with pytest.raises(BusError) as info:
        master.wait("doubler", 0, DEADLINE_S)
    assert str(info.value) == (
        "service 'doubler' failed at t=0 s: ZeroDivisionError: unlucky input 13 "
        "(in helpers_bus:Doubler.step)"
    )


def test_two_masters_with_the_same_run_id_do_not_hear_each_other():
    run_id = new_run_id()
    with BusMaster(run_id) as one, BusMaster(run_id) as two:
        assert one.endpoint != two.endpoint
        start(one, spec_for(one, "doubler"), "thread")
        start(two, spec_for(two, "doubler"), "thread")
        for n in range(5):
            t_ns = n * 25_000_000
            one.publish("src", X, t_ns, np.array([1.0 + n]))
            two.publish("src", X, t_ns, np.array([100.0 + n]))
            one.tick("doubler", t_ns, "steer", {"x": t_ns})
            two.tick("doubler", t_ns, "steer", {"x": t_ns})
            assert one.wait("doubler", t_ns, DEADLINE_S)[0]["y"].tolist() == [2.0 * (1.0 + n)]
            assert two.wait("doubler", t_ns, DEADLINE_S)[0]["y"].tolist() == [2.0 * (100.0 + n)]
        assert one.stop("doubler", DEADLINE_S) == two.stop("doubler", DEADLINE_S) == {"steps": 5.0}


def test_wait_alive_names_the_services_that_never_appeared(master):
    start(master, spec_for(master, "tracker"), "thread")
    with pytest.raises(BusError) as info:
        master.wait_alive(["tracker", "estimator", "controller"], timeout_s=0.2)
    assert str(info.value) == (
        "services 'estimator', 'controller' never appeared on the bus within 0.2 s"
    )


def test_a_service_that_cannot_start_fails_wait_alive_at_once(master, tmp_path):
    spec = dataclasses.replace(spec_for(master, "controller"), class_path="helpers_bus:Nothing")
    thread = start_service_thread(spec)
    proc = spawn_service_process(spec, log=tmp_path / "controller.log")
    with pytest.raises(BusError) as info:
        master.wait_alive(["controller"], ALIVE_S, hosts={"controller": thread})
    assert str(info.value) == (
        "service 'controller' ended (unknown component class 'helpers_bus:Nothing': "
        "helpers_bus has no 'Nothing') before appearing on the bus"
    )
    with pytest.raises(BusError, match="service 'controller' exited with status 1 before"):
        master.wait_alive(["controller"], ALIVE_S, hosts={"controller": proc})
    assert (
        "TwinError: unknown component class 'helpers_bus:Nothing'"
        in (tmp_path / "controller.log").read_text()
    )


def test_a_service_thread_ends_when_the_master_closes():
    bus = BusMaster(new_run_id())
    thread = start(bus, spec_for(bus, "doubler"), "thread")
    bus.close()
    thread.join(timeout=DEADLINE_S)
    assert not thread.is_alive()
    assert "the master's liveliness token dropped" in str(thread.error)


def test_spec_json_round_trips():
    spec = ServiceSpec(
        "r1", "tcp/127.0.0.1:1", "c", DOUBLER, {"gain": 3.0}, 25, 7, {"x": "k"}, {}, "ab" * 32
    )
    assert ServiceSpec.from_json(spec.to_json()) == spec


def test_serve_with_a_bad_spec_exits_1(capsys):
    assert twin_main(["serve", "--spec-json", '{"name": "c"}']) == 1
    assert capsys.readouterr().err.strip() == (
        "BusError: service spec: expected keys run_id, endpoint, name, class_path, params, "
        "period_ns, seed, inputs, security, key, state_dir, restore_path; missing: run_id, "
        "endpoint, class_path, key; unknown: none"
    )


# --------------------------------------------------------------------------- who may speak


def rogue_session(bus: BusMaster):
    """A session holding the run's password (as the run's devices do), on the run's bus."""
    security = BusSecurity.from_mapping(bus.security.to_mapping())
    return open_session(listen=False, connect=[bus.endpoint], security=security)[0]


def put_signed(session, key_hex: str, key_expr: str, message: dict) -> None:
    payload = encode_json(message)
    attachment = signature(bytes.fromhex(key_hex), signing_prefix(key_expr), payload)
    session.put(key_expr, payload, attachment=attachment)


def test_the_private_bus_lives_in_a_folder_of_the_users_own_and_goes_with_the_run():
    bus = BusMaster(new_run_id())
    folder = Path(bus.endpoint.removeprefix("unixsock-stream/")).parent
    password_env = bus.security.password_env
    assert bus.endpoint == f"unixsock-stream/{folder}/bus.sock"
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    assert stat.S_ISSOCK((folder / "bus.sock").stat().st_mode)
    assert not Path(bus.security.users).exists()  # the dictionary was read, then deleted
    password = os.environ[password_env]
    assert len(password) >= 32 and password not in json.dumps(bus.security.to_mapping())
    bus.close()
    assert not folder.exists() and password_env not in os.environ


def test_a_session_without_the_runs_password_cannot_connect(master):
    with pytest.raises(BusError, match="cannot connect to unixsock-stream/"):
        open_session(listen=False, connect=[master.endpoint])
    wrong = BusSecurity.from_mapping({**master.security.to_mapping(), "password_env": "NOPE"})
    with pytest.raises(BusError, match="expected the password of user 'twin'"):
        open_session(listen=False, connect=[master.endpoint], security=wrong)


def test_another_local_user_cannot_reach_the_socket(master):
    """Stopped by the folder's mode: the kernel refuses the connection, before any zenoh."""
    prefix, reason = attack_bus.as_another_user()
    if prefix is None:
        pytest.skip(reason)
    path = master.endpoint.removeprefix("unixsock-stream/")
    probe = f"import socket; socket.socket(socket.AF_UNIX).connect({path!r})"
    done = subprocess.run([*prefix, "-c", probe], capture_output=True, text=True, timeout=30)
    assert done.returncode == 1
    assert done.stderr.strip().endswith("PermissionError: [Errno 13] Permission denied")


def test_a_signed_reply_to_a_tick_not_sent_is_dropped_and_counted(master):
    spec = start(master, spec_for(master, "doubler"), "thread").spec
    rogue = rogue_session(master)
    try:
        acks = f"twin/{master.run_id}/doubler/@ack"
        future = {"t_ns": 50_000_000, "outputs": {"y": [9.0], "noise": [0.0]}, "events": [],
                  "error": None}  # fmt: skip
        put_signed(rogue, spec.key, acks, future)  # before any tick: nothing asked
        master.publish("src", X, 0, np.array([1.0]))
        master.tick("doubler", 0, "steer", {"x": 0})
        assert master.wait("doubler", 0, DEADLINE_S)[0]["y"].tolist() == [2.0]
        master.publish("src", X, 50_000_000, np.array([3.0]))
        master.tick("doubler", 50_000_000, "steer", {"x": 50_000_000})
        assert master.wait("doubler", 50_000_000, DEADLINE_S)[0]["y"].tolist() == [6.0]
        assert master.guard.metrics() == {"rejected_messages": 1.0, "rejected.unasked_stamp": 1.0}
    finally:
        rogue.close()


def test_a_replayed_tick_is_dropped_by_the_service_and_counted(master):
    spec = start(master, spec_for(master, "doubler"), "thread").spec
    rogue = rogue_session(master)
    try:
        master.publish("src", X, 25_000_000, np.array([1.0]))
        master.tick("doubler", 25_000_000, "steer", {"x": 25_000_000})
        master.wait("doubler", 25_000_000, DEADLINE_S)
        ticks = f"twin/{master.run_id}/doubler/@tick"
        for t_ns in (0, 25_000_000):  # older, and the same again: never stepped twice
            put_signed(rogue, spec.key, ticks, {"t_ns": t_ns, "phase": "steer",
                                                "inputs": {"x": [13.0]}})  # fmt: skip
        master.publish("src", X, 50_000_000, np.array([2.0]))
        master.tick("doubler", 50_000_000, "steer", {"x": 50_000_000})
        assert master.wait("doubler", 50_000_000, DEADLINE_S)[0]["y"].tolist() == [4.0]
        assert master.stop("doubler", DEADLINE_S) == {
            "steps": 2.0,
            "rejected_messages": 2.0,
            "rejected.stale_tick": 2.0,
        }
    finally:
        rogue.close()


def test_neither_the_key_nor_the_password_is_on_a_service_processs_command_line(master, tmp_path):
    spec = spec_for(master, "doubler")
    proc = start(master, spec, "process", tmp_path)
    try:
        command_line = Path(f"/proc/{proc.pid}/cmdline").read_bytes()
        assert b"serve\0--spec\0-" in command_line
        assert spec.key.encode() not in command_line
        assert os.environ[master.security.password_env].encode() not in command_line
        master.tick("doubler", 0, "steer", {"x": None})
        assert master.wait("doubler", 0, DEADLINE_S)[0]["y"].tolist() == [1.0]
        master.stop("doubler", DEADLINE_S)
    finally:
        proc.wait(timeout=DEADLINE_S)


def test_a_state_save_answer_not_asked_for_is_dropped_and_counted(master, tmp_path):
    # a signed Saved the master did not ask for (its next index) would have been taken as the
    # answer to that save, with no state file behind it
    master.state_dir = tmp_path
    spec = dataclasses.replace(spec_for(master, "doubler"), state_dir=str(tmp_path))
    start(master, spec, "thread")
    rogue = rogue_session(master)
    try:
        acks = f"twin/{master.run_id}/doubler/@ack"
        for index in (1, 2):
            put_signed(rogue, spec.key, acks, {"t_ns": None, "saved": index, "error": None})
        master.publish("src", X, 0, np.array([1.0]))
        master.tick("doubler", 0, "steer", {"x": 0})
        master.wait("doubler", 0, DEADLINE_S)
        state = master.save_state("doubler", DEADLINE_S)
        assert sorted(state) == ["component", "held", "initialized", "values"]
        assert master.guard.metrics() == {"rejected_messages": 2.0, "rejected.unasked_save": 2.0}
    finally:
        rogue.close()


def test_a_replayed_state_save_is_dropped_by_the_service_and_counted(master, tmp_path):
    master.state_dir = tmp_path
    spec = dataclasses.replace(spec_for(master, "doubler"), state_dir=str(tmp_path))
    start(master, spec, "thread")
    rogue = rogue_session(master)
    try:
        master.publish("src", X, 0, np.array([1.0]))
        master.tick("doubler", 0, "steer", {"x": 0})
        master.wait("doubler", 0, DEADLINE_S)
        master.save_state("doubler", DEADLINE_S)
        ticks = f"twin/{master.run_id}/doubler/@tick"
        for index in (1, 0):  # the same save again, and an older one: never written twice
            put_signed(rogue, spec.key, ticks, {"save": index})
        master.publish("src", X, 25_000_000, np.array([2.0]))
        master.tick("doubler", 25_000_000, "steer", {"x": 25_000_000})
        assert master.wait("doubler", 25_000_000, DEADLINE_S)[0]["y"].tolist() == [4.0]
        assert sorted(p.name for p in tmp_path.iterdir()) == []
        assert master.stop("doubler", DEADLINE_S) == {
            "steps": 2.0,
            "rejected_messages": 2.0,
            "rejected.stale_save": 2.0,
        }
    finally:
        rogue.close()
