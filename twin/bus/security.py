"""How the bus is protected: a private bus by default; TLS, authentication and access control
when it leaves the machine.

**The default (no ``bus:`` block): a private bus.** :class:`PrivateBus` gives each run

- a folder only this user can open (``mkdtemp``, mode 0700) holding the master's Unix socket
  (``unixsock-stream/<folder>/bus.sock``): another local user cannot even connect, the kernel
  refuses them (``EACCES``);
- a per-run password (zenoh user/password authentication): the master's session checks every
  connecting session against a dictionary that holds only this run's user, written 0600 into the
  private folder and deleted as soon as the master's session has read it. The password reaches
  the run's own sessions (service threads and processes, device emulators, adapters) through
  this process's environment (``TWIN_BUS_PASSWORD_<random>``, inherited by the processes the run
  starts, never on a command line). A process of the same user that was not given it cannot
  open a session on the bus;
- on top of the transport, each service's own key: every tick the master sends a service and
  every reply it takes back is signed with that service's key (HMAC-SHA256, :mod:`twin.bus`),
  so even a session that holds the run's password (a device emulator, another service) cannot
  speak for a service; the master also drops any reply to a tick it did not send.

What it does not protect against: root, and this user's own processes that read the run's
memory, environment or private folder (they can ptrace the run anyway); a session holding the
run's password can still read the bus and flood it (denial of service, not forgery).

**Off the machine**, a scenario's ``bus:`` block (or ``twin run --bus-config ...``) that listens
anywhere else must say how the bus is protected::

    bus:
      listen: tls/0.0.0.0:7447
      tls: {ca: certs/ca.crt, certificate: certs/master.crt, private_key: certs/master.key}
      auth: {users: certs/users.txt, user: master, password_env: TWIN_BUS_PASSWORD}
      writers: {"twin/*/transmission/gw/setpoint": [master]}

- ``tls``: the CA every session trusts, and the master's certificate and key (``tls/...``
  endpoints only);
- ``auth``: ``users`` is zenoh's dictionary file (``user:password`` lines) the master checks
  every connecting session against; ``user`` and the password in the environment variable
  ``password_env`` are the credentials of the twin's own sessions (services, emulators,
  adapters). A session without valid credentials cannot connect;
- ``writers``: for each key expression, the only users allowed to put on it. Every other user
  of the dictionary is denied ``put`` and ``delete`` there by the master's access control, so a
  setpoint key can be written by the controller alone.

The services' keys sign the lock-step messages on such a bus too. A ``bus.listen`` on a loopback
TCP port without ``auth`` is a public bus: any local user can connect, read it and write device
keys; only the services' signed messages stay safe there.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twin.core.errors import BusError, Problem, ScenarioError
from twin.core.yamlfile import read_yaml_file

LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]", "::1")
BUS_KEYS = ("deadline", "listen", "tls", "auth", "writers")


@dataclass(frozen=True)
class BusSecurity:
    """How the bus is protected; paths are absolute (resolved against the scenario file).

    ``password`` is read from ``password_env`` when the configuration is applied, never stored
    in a scenario or a recording.
    """

    listen: str = ""
    ca: str = ""
    certificate: str = ""
    private_key: str = ""
    users: str = ""
    user: str = ""
    password_env: str = ""
    writers: Mapping[str, tuple[str, ...]] = field(default_factory=dict)

    @property
    def enabled(self) -> bool:
        return bool(self.listen)

    def to_mapping(self) -> dict[str, Any]:
        out = {k: getattr(self, k) for k in ("listen", "ca", "certificate", "private_key")}
        out.update(users=self.users, user=self.user, password_env=self.password_env)
        out["writers"] = {k: list(v) for k, v in self.writers.items()}
        return out

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> BusSecurity:
        writers = {str(k): tuple(v) for k, v in dict(data.get("writers", {})).items()}
        return cls(**{**dict(data), "writers": writers})


def is_loopback(endpoint: str) -> bool:
    """``tcp/127.0.0.1:7447`` -> True; ``tls/0.0.0.0:7447`` -> False."""
    _, _, address = endpoint.partition("/")
    host = address.rsplit(":", 1)[0]
    return host in LOOPBACK_HOSTS


def read_users(path: str) -> list[str]:
    """The user names of a zenoh dictionary file (``user:password`` per line)."""
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise BusError(f"cannot read the bus users file {path}: {exc.strerror}") from None
    users = [line.split(":", 1)[0].strip() for line in lines if ":" in line]
    if not users:
        raise BusError(f"{path}: expected 'user:password' lines, found none")
    return users


def _put(config: Any, key: str, value: Any) -> None:
    config.insert_json5(key, json.dumps(value))


def apply_security(config: Any, security: BusSecurity, *, listening: bool) -> None:
    """Add TLS, credentials and (for the listening master) access control to a zenoh config."""
    if not security.enabled:
        return
    if security.ca:
        _put(config, "transport/link/tls/root_ca_certificate", security.ca)
    if listening and security.certificate:
        _put(config, "transport/link/tls/listen_certificate", security.certificate)
        _put(config, "transport/link/tls/listen_private_key", security.private_key)
    if security.user:
        password = os.environ.get(security.password_env, "") if security.password_env else ""
        if not password:
            raise BusError(
                f"bus auth: expected the password of user '{security.user}' in the environment "
                f"variable {security.password_env or '(auth.password_env not set)'}"
            )
        _put(config, "transport/auth/usrpwd/user", security.user)
        _put(config, "transport/auth/usrpwd/password", password)
    if listening and security.users:
        _put(config, "transport/auth/usrpwd/dictionary_file", security.users)
        if security.writers:
            _put(config, "access_control", access_control(security))


def access_control(security: BusSecurity) -> dict[str, Any]:
    """The master's ACL: on each ``writers`` key, deny put/delete to every other known user."""
    users = read_users(security.users)
    rules, subjects, policies = [], [], []
    for i, (key, allowed) in enumerate(sorted(security.writers.items())):
        others = [u for u in users if u not in allowed]
        if not others:
            continue
        rules.append(
            {
                "id": f"writers-{i}",
                "permission": "deny",
                "flows": ["ingress"],
                "messages": ["put", "delete"],
                "key_exprs": [key],
            }
        )
        subjects.append({"id": f"not-writers-{i}", "usernames": others})
        policies.append({"rules": [f"writers-{i}"], "subjects": [f"not-writers-{i}"]})
    return {
        "enabled": True,
        "default_permission": "allow",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def check_bus_block(
    bus: Mapping[str, Any], scenario_path: Path, problem: Any
) -> BusSecurity | None:
    """Validate the security keys of a scenario's ``bus:`` block (``deadline`` is the
    scenario's); None when the bus stays on loopback."""
    listen = bus.get("listen")
    if listen is None:
        for key in ("tls", "auth", "writers"):
            if key in bus:
                problem(f"bus.{key}: only with bus.listen (the bus is on loopback)", "bus", key)
        return None
    if not isinstance(listen, str) or "/" not in listen:
        problem(f"bus.listen: expected an endpoint like tls/0.0.0.0:7447, got {listen!r}", "bus")
        return None

    def path_of(value: Any, what: str) -> str:
        if not isinstance(value, str) or not value:
            problem(f"bus.{what}: expected a file path, got {value!r}", "bus")
            return ""
        path = (scenario_path.parent / value).resolve()
        if not path.exists():
            problem(f"bus.{what}: {path} does not exist", "bus")
        return str(path)

    tls = bus.get("tls") or {}
    auth = bus.get("auth") or {}
    if not isinstance(tls, dict) or not isinstance(auth, dict):
        problem("bus.tls and bus.auth: expected mappings", "bus")
        return None
    remote = not is_loopback(listen)
    if remote and not listen.startswith("tls/"):
        problem(f"bus.listen: {listen} leaves loopback: expected a tls/ endpoint", "bus", "listen")
    if remote and (not tls or not auth):
        problem(
            f"bus.listen: {listen} leaves loopback: expected bus.tls and bus.auth", "bus", "listen"
        )
    writers = bus.get("writers") or {}
    if not isinstance(writers, dict) or not all(
        isinstance(v, list) and all(isinstance(u, str) for u in v) for v in writers.values()
    ):
        problem("bus.writers: expected {key expression: [user, ...]}", "bus", "writers")
        writers = {}
    security = BusSecurity(
        listen=listen,
        ca=path_of(tls["ca"], "tls.ca") if "ca" in tls else "",
        certificate=path_of(tls["certificate"], "tls.certificate") if "certificate" in tls else "",
        private_key=path_of(tls["private_key"], "tls.private_key") if "private_key" in tls else "",
        users=path_of(auth["users"], "auth.users") if "users" in auth else "",
        user=str(auth.get("user", "")),
        password_env=str(auth.get("password_env", "")),
        writers={k: tuple(v) for k, v in writers.items()},
    )
    if writers and not security.users:
        problem("bus.writers: needs bus.auth.users (access control names users)", "bus")
    return security


def with_bus_config(scenario: Any, path: Path) -> Any:
    """The scenario with the bus security of a YAML file (``twin run --bus-config``): the same
    keys as a scenario's ``bus:`` block, paths relative to that file."""
    import dataclasses

    _, data, lines = read_yaml_file(Path(path), "bus config")
    problems: list[Problem] = []

    def problem(message: str, *at: Any, where: str | None = None) -> None:
        problems.append(Problem(message, line=lines.get(*at[1:]), where=where))

    if not isinstance(data, dict):
        raise ScenarioError(str(path), [Problem("expected a mapping of bus keys", line=1)])
    for key in data:
        if key not in BUS_KEYS or key == "deadline":
            problem(f"unknown key '{key}' (expected: listen, tls, auth, writers)", "bus", key)
    security = check_bus_block(data, Path(path), problem)
    if problems:
        raise ScenarioError(str(path), problems)
    return dataclasses.replace(scenario, bus_security=security)


PRIVATE_USER = "twin"
"""The one user of a private bus: every session of the run (the run holds the password)."""
SOCKET_NAME = "bus.sock"
_MAX_SOCKET_PATH = 100  # sun_path holds 108 bytes on Linux


def password_env() -> str:
    """A fresh name for the environment variable that carries a private bus's password to the
    run's sessions (unique per bus: two buses of one process, even of one run id, never share
    it)."""
    return f"TWIN_BUS_PASSWORD_{secrets.token_hex(6)}"


class PrivateBus:
    """The private folder, socket and per-run password of one run's default bus.

    ``security`` configures the master (listening on the socket, checking the dictionary) and,
    as a mapping (no password in it), every session of the run. Call :meth:`opened` once the
    master's session is open (the dictionary is deleted) and :meth:`close` when the run ends
    (the folder and the environment variable are removed). Idempotent.
    """

    def __init__(self, run_id: str):
        self.run_id = run_id
        self.folder = Path(tempfile.mkdtemp(prefix="twin-bus-"))  # mode 0700
        if len(str(self.folder / SOCKET_NAME)) > _MAX_SOCKET_PATH:
            shutil.rmtree(self.folder, ignore_errors=True)
            self.folder = Path(tempfile.mkdtemp(prefix="twin-bus-", dir="/tmp"))
        os.chmod(self.folder, 0o700)
        self.env = password_env()
        password = secrets.token_urlsafe(24)
        users = self.folder / "users"
        descriptor = os.open(users, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(descriptor, "w", encoding="utf-8") as handle:
            handle.write(f"{PRIVATE_USER}:{password}\n")
        os.environ[self.env] = password
        self.security = BusSecurity(
            listen=f"unixsock-stream/{self.folder / SOCKET_NAME}",
            users=str(users),
            user=PRIVATE_USER,
            password_env=self.env,
        )

    def opened(self) -> None:
        """The master's session has read the dictionary: delete it."""
        with contextlib.suppress(FileNotFoundError):
            os.remove(self.security.users)

    def close(self) -> None:
        self.opened()
        os.environ.pop(self.env, None)
        shutil.rmtree(self.folder, ignore_errors=True)
