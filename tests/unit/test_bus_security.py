"""A bus off loopback: TLS, user/password authentication, and only the controller writes
setpoints. Certificates are made at test time with the openssl command into tmp_path."""

from __future__ import annotations

import queue
import shutil
import socket
import subprocess
import textwrap

import pytest

from twin.bus.device_link import KeyLink
from twin.bus.lockstep import BusMaster, new_run_id, open_session
from twin.bus.security import BusSecurity
from twin.core.errors import BusError, ScenarioError
from twin.scenario.load import load_scenario

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl")
PASSWORDS = {"master": "m4ster", "controller": "c0ntrol", "gateway": "g4te", "viewer": "v1ew"}


def openssl(*args, cwd):
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = tmp_path_factory.mktemp("certs")
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    openssl("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.crt", "-days", "1",
            "-subj", "/CN=needle-twin test CA", cwd=d)  # fmt: skip
    openssl("req", *ec, "-keyout", "master.key", "-out", "master.csr", "-subj", "/CN=localhost",
            cwd=d)  # fmt: skip
    (d / "san.cnf").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    openssl("x509", "-req", "-in", "master.csr", "-CA", "ca.crt", "-CAkey", "ca.key",
            "-CAcreateserial", "-out", "master.crt", "-days", "1", "-extfile", "san.cnf",
            cwd=d)  # fmt: skip
    (d / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in PASSWORDS.items()))
    return d


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def security(certs, user="", **change) -> BusSecurity:
    base = dict(
        listen=f"tls/127.0.0.1:{free_port()}",
        ca=str(certs / "ca.crt"),
        certificate=str(certs / "master.crt"),
        private_key=str(certs / "master.key"),
        users=str(certs / "users.txt"),
        user=user,
        password_env=f"TWIN_TEST_PASSWORD_{user.upper()}" if user else "",
    )
    return BusSecurity(**{**base, **change})


@pytest.fixture
def passwords(monkeypatch):
    for user, password in PASSWORDS.items():
        monkeypatch.setenv(f"TWIN_TEST_PASSWORD_{user.upper()}", password)


def test_setpoints_from_an_unauthenticated_or_unauthorised_session_are_refused(
    certs, passwords, monkeypatch
):
    run = new_run_id()
    setpoint_key = f"twin/{run}/transmission/gw/setpoint"
    master_security = security(certs, writers={setpoint_key: ("controller",)})
    with BusMaster(run, security=master_security) as bus:
        assert bus.endpoint == master_security.listen

        def client(user: str) -> KeyLink:
            as_user = {**master_security.to_mapping(), "user": user,
                       "password_env": f"TWIN_TEST_PASSWORD_{user.upper()}"}  # fmt: skip
            return KeyLink(bus.endpoint, security=as_user)

        gateway = client("gateway")
        setpoints = gateway.inbox(setpoint_key)
        others = gateway.inbox(f"twin/{run}/viewer/note")
        controller, viewer = client("controller"), client("viewer")
        try:
            controller.publisher(setpoint_key)({"seq": 1, "from": "controller"})
            assert setpoints.get(timeout=10) == b'{"seq":1,"from":"controller"}'
            # an authenticated user who is not the setpoint key's writer: denied by the ACL
            viewer.publisher(setpoint_key)({"seq": 2, "from": "viewer"})
            viewer.publisher(f"twin/{run}/viewer/note")({"after": "setpoint"})
            assert others.get(timeout=10) == b'{"after":"setpoint"}'  # same link, FIFO
            with pytest.raises(queue.Empty):
                setpoints.get_nowait()
        finally:
            for link in (controller, viewer, gateway):
                link.close()
        # no credentials, or the wrong password: the session cannot even connect
        anonymous = BusSecurity(listen=master_security.listen, ca=master_security.ca)
        with pytest.raises(BusError, match="cannot open a secured zenoh session"):
            open_session(listen=False, connect=[bus.endpoint], security=anonymous)
        monkeypatch.setenv("TWIN_TEST_PASSWORD_CONTROLLER", "guess")
        wrong = security(certs, user="controller", listen=master_security.listen)
        with pytest.raises(BusError, match="cannot open a secured zenoh session"):
            open_session(listen=False, connect=[bus.endpoint], security=wrong)
        # and without TLS there is no link at all
        with pytest.raises(BusError, match="cannot connect"):
            open_session(listen=False, connect=[bus.endpoint.replace("tls/", "tcp/")])


def test_a_bus_off_loopback_needs_tls_and_auth(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(
        textwrap.dedent(
            """\
            name: open
            duration: 100 ms
            components:
              src: {class: "toys:Counter", period: 4 ms}
            bus:
              listen: tcp/0.0.0.0:7447
              writers: {"twin/*/setpoint": [controller]}
            """
        )
    )
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert [(p.line, p.message) for p in info.value.problems] == [
        (6, "bus.listen: tcp/0.0.0.0:7447 leaves loopback: expected a tls/ endpoint"),
        (6, "bus.listen: tcp/0.0.0.0:7447 leaves loopback: expected bus.tls and bus.auth"),
        (5, "bus.writers: needs bus.auth.users (access control names users)"),
    ]


def test_a_run_on_a_secured_bus_from_the_cli(certs, passwords, tmp_path):
    from twin.cli import main as twin_main

    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        textwrap.dedent(
            """\
            name: secured
            duration: 100 ms
            components:
              src: {class: "toys:Counter", period: 4 ms}
            services:
              inc: {class: "toys:AddOne", period: 25 ms}
            connections:
              - src.count -> inc.x
            """
        )
    )
    config = tmp_path / "bus.yaml"
    config.write_text(
        textwrap.dedent(
            f"""\
            listen: tls/127.0.0.1:{free_port()}
            tls: {{ca: {certs}/ca.crt, certificate: {certs}/master.crt,
                  private_key: {certs}/master.key}}
            auth: {{users: {certs}/users.txt, user: controller,
                   password_env: TWIN_TEST_PASSWORD_CONTROLLER}}
            """
        )
    )
    args = ["run", str(scenario), "--bus-config", str(config), "--out", str(tmp_path), "--json"]
    assert twin_main(args) == 0
    config.write_text(config.read_text() + "bogus: 1\n")
    assert twin_main(args) == 1
