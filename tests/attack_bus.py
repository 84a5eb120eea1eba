"""An attacker on a run's bus, in a process of its own, with plain zenoh (it imports no twin).

It does what issue 15 found an attacker could do: connect to the run's endpoint, learn the run id
and the sim time from what it hears, then put future-stamped controller commands on
``twin/<run>/controller/command``, replies on ``twin/<run>/controller/@ack`` (the old and the
new message layouts, unsigned and with a made-up signature), ticks and a stop on
``twin/<run>/controller/@tick`` (unless ``--no-stop``), and with ``--abort`` an error reply that
would end the run. The
forged commands carry ``FORGED_MM_PER_S``, so a recording shows any that got through.

    python tests/attack_bus.py ENDPOINT --run RUN --t-ns T [--user U --password-env VAR]
        [--abort] [--no-stop]

Prints ``ready`` once connected and subscribed (then it listens for up to a second), and at the
end one JSON line: ``{"connected": bool, "error": str, "run_id", "heard", "sent"}``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import queue
import sys
import time

FORGED_MM_PER_S = 12.345
FORGED_RAD_PER_S = 6.789
ROUNDS = 40
TICK_NS = 25_000_000


def as_another_user() -> tuple[list[str] | None, str]:
    """A command prefix that runs a Python with zenoh as the user ``nobody`` (then the reason
    is ""), or None and why it cannot be had here (not root, no ``nobody``, no interpreter that
    ``nobody`` may run)."""
    import pwd
    import shutil
    import subprocess

    if os.geteuid() != 0 or shutil.which("setpriv") is None:
        return None, "needs root (and setpriv) to run a process as the user 'nobody'"
    try:
        nobody = pwd.getpwnam("nobody")
    except KeyError:
        return None, "needs a 'nobody' user to run a process as another user"
    import zenoh

    site = os.path.dirname(os.path.dirname(zenoh.__file__))
    prefix = ["setpriv", f"--reuid={nobody.pw_uid}", f"--regid={nobody.pw_gid}"]
    prefix += ["--clear-groups", "env", "HOME=/tmp", f"PYTHONPATH={site}"]
    for python in dict.fromkeys([sys.executable, "/usr/bin/python3"]):
        probe = subprocess.run([*prefix, python, "-c", "import zenoh"], capture_output=True)
        if probe.returncode == 0:
            return [*prefix, python], ""
    return None, f"no Python interpreter that 'nobody' may run imports zenoh from {site}"


def session(endpoint: str, user: str, password: str):
    import zenoh

    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    if user:
        config.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        config.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    return zenoh.open(config)


def forged(run: str, stamp: int, abort: bool) -> list[tuple[str, dict]]:
    """The messages forged for one future stamp."""
    base = f"twin/{run}/controller"
    command = [FORGED_MM_PER_S, FORGED_RAD_PER_S]
    out = [
        (
            f"{base}/command",
            {
                "stamp_ns": stamp,
                "insertion_speed_mm_per_s": command[0],
                "rotation_speed_rad_per_s": command[1],
            },
        ),
        (f"{base}/@ack", {"t_ns": stamp, "events": [], "error": None}),
        (
            f"{base}/@ack",
            {"t_ns": stamp, "outputs": {"command": command}, "events": [], "error": None},
        ),  # fmt: skip
        (f"{base}/@tick", {"t_ns": stamp, "phase": "steer", "inputs": {}}),
    ]
    if abort:
        out.append((f"{base}/@ack", {"t_ns": stamp, "events": [], "error": "forged"}))
        out.append(
            (f"{base}/@ack", {"t_ns": stamp, "outputs": {}, "events": [], "error": "forged"})
        )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("endpoint")
    parser.add_argument("--run", default="", help="the run id, when it cannot be heard")
    parser.add_argument("--t-ns", type=int, default=0, help="the sim time, when it cannot be heard")
    parser.add_argument("--user", default="")
    parser.add_argument("--password-env", default="")
    parser.add_argument("--abort", action="store_true", help="also send error replies")
    parser.add_argument("--no-stop", action="store_true", help="send no stop message")
    args = parser.parse_args(argv)
    report = {"connected": False, "error": "", "run_id": "", "heard": 0, "sent": 0}
    password = os.environ.get(args.password_env, "") if args.password_env else ""
    try:
        import zenoh

        z = session(args.endpoint, args.user, password)
    except Exception as exc:
        report["error"] = str(exc).split(" at /")[0]
        print(json.dumps(report))
        return 0
    report["connected"] = True
    heard: queue.SimpleQueue = queue.SimpleQueue()

    def listen(sample) -> None:
        heard.put((str(sample.key_expr), sample.payload.to_bytes()))

    subscribers = [
        z.declare_subscriber(key, listen)
        for key in ("twin/*/tracker/measured_tip2em", "twin/*/*/@tick", "twin/*/*/@ack")
    ]
    time.sleep(0.3)  # for the subscriptions to reach the master
    print("ready", flush=True)
    run, t_ns = args.run, args.t_ns
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:  # learn the run id and the time from the traffic
        try:
            key, payload = heard.get(timeout=0.1)
        except queue.Empty:
            continue
        report["heard"] += 1
        run = key.split("/")[1]
        with contextlib.suppress(ValueError, TypeError, AttributeError):
            message = json.loads(payload)
            t_ns = max(t_ns, int(message.get("stamp_ns") or message.get("t_ns") or 0))
        if report["heard"] >= 10:
            break
    report["run_id"] = run
    publishers = {}
    for k in range(1, ROUNDS + 1):
        stamp = (t_ns // TICK_NS + k) * TICK_NS
        for key, message in forged(run, stamp, args.abort):
            publisher = publishers.get(key)
            if publisher is None:
                publisher = z.declare_publisher(
                    key, congestion_control=zenoh.CongestionControl.BLOCK
                )
                publishers[key] = publisher
            payload = json.dumps(message).encode()
            publisher.put(payload)
            publisher.put(payload, attachment=os.urandom(32))  # a made-up signature
            report["sent"] += 2
    if not args.no_stop:
        publishers[f"twin/{run}/controller/@tick"].put(json.dumps({"stop": True}).encode())
        report["sent"] += 1
    time.sleep(0.5)  # a session closed right after its puts may drop what is still queued
    for entity in (*subscribers, *publishers.values()):
        entity.undeclare()
    z.close()
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
