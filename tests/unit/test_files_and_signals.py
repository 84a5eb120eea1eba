"""A full disk, a read-only or impossible output folder, Ctrl-C at any moment and two sweeps on
one folder: one line each, what was recorded before the fault kept and readable (issue 15)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from twin.cli import main as twin_main
from twin.recording.reader import RESULT_METADATA, open_recording

ROOT = Path(__file__).resolve().parents[2]
TESTS = ROOT / "tests"
SCENARIO = ROOT / "scenarios" / "gelatin-6dof-smc.yaml"
TOY = """\
name: toy
duration: 20 s
components:
  src: {class: "toys:Counter", period: 1 ms}
  noise: {class: "toys:Noise", period: 1 ms}
  inc: {class: "toys:AddOne", period: 1 ms}
connections:
  - src.count -> inc.x
"""


def write(tmp_path: Path, text: str, name: str) -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


@contextlib.contextmanager
def tmpfs(path: Path, size: str, *options: str):
    """A small tmpfs at ``path`` (needs root and mount rights; the test skips without)."""
    path.mkdir(parents=True, exist_ok=True)
    opts = ",".join((f"size={size}", *options))
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)], capture_output=True
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def twin_limited(args: list[str], file_size_limit: int, cwd: Path) -> subprocess.CompletedProcess:
    """``twin ARGS`` in a process whose files may not grow past ``file_size_limit`` bytes: the
    kernel refuses the write that would (EFBIG), as a full disk refuses it (ENOSPC)."""
    code = textwrap.dedent(
        f"""
        import resource, signal, sys
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, ({file_size_limit}, {file_size_limit}))
        from twin.cli import main
        sys.exit(main({args!r}))
        """
    )
    env = {**os.environ, "PYTHONPATH": str(TESTS)}
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, env=env
    )


def assert_kept_and_readable(path: Path) -> None:
    recording = open_recording(path)
    assert recording.recovered
    assert recording.message_count > 1000
    assert "scenario_text" in recording.metadata["twin.run"]
    assert RESULT_METADATA not in recording.metadata
    assert sum(1 for _ in recording.messages()) == recording.message_count


def test_a_full_disk_is_one_line_and_keeps_what_was_written(tmp_path):
    scenario = write(tmp_path, TOY, "toy.yaml")
    with tmpfs(tmp_path / "disk", "600k") as disk:
        done = subprocess.run(
            [sys.executable, "-m", "twin", "run", str(scenario), "--out", str(disk)],
            capture_output=True,
            text=True,
            env={**os.environ, "PYTHONPATH": str(TESTS)},
        )
        assert done.returncode == 1
        (line,) = done.stderr.splitlines()
        path = disk / "toy-0.mcap"
        assert line.startswith(f"RecordingError: cannot write the recording {path} at sim time ")
        assert line.endswith(
            ": No space left on device; what was written before is kept "
            f"({path.stat().st_size:,} bytes, `twin info` recovers it)"
        )
        assert_kept_and_readable(path)


def test_a_write_refused_by_the_kernel_is_one_line_and_keeps_what_was_written(tmp_path):
    # the same fault without root: a file size limit makes the kernel refuse the write
    scenario = write(tmp_path, TOY, "toy.yaml")
    done = twin_limited(["run", str(scenario), "--out", "out"], 600_000, tmp_path)
    assert done.returncode == 1
    (line,) = done.stderr.splitlines()
    path = tmp_path / "out" / "toy-0.mcap"
    assert line.startswith(f"RecordingError: cannot write the recording {path} at sim time ")
    assert "File too large; what was written before is kept" in line
    assert_kept_and_readable(path)


@contextlib.contextmanager
def read_only_folder(path: Path):
    """A folder nobody may write: a read-only tmpfs as root (who ignores permissions), else a
    folder without write permission; with the error text each gives."""
    if os.geteuid() == 0:
        with tmpfs(path, "64k", "ro") as folder:
            yield folder, "Read-only file system"
        return
    path.mkdir()
    path.chmod(0o555)
    try:
        yield path, "Permission denied"
    finally:
        path.chmod(0o755)


def test_a_read_only_output_folder_is_one_line(tmp_path, capsys):
    scenario = write(tmp_path, TOY, "toy.yaml")
    with read_only_folder(tmp_path / "ro") as (folder, why):
        assert twin_main(["run", str(scenario), "--out", str(folder)]) == 1
        assert capsys.readouterr().err == (
            f"RecordingError: cannot write the recording {folder}/toy-0.mcap: {why}\n"
        )
        campaign = write(tmp_path, "scenario: toy.yaml\n", "c.yaml")
        assert twin_main(["sweep", str(campaign), "--out", str(folder / "sweep")]) == 1
        assert capsys.readouterr().err == (
            f"TwinError: cannot use {folder}/sweep for output: {why}\n"
        )


def test_an_output_folder_that_cannot_exist_is_one_line(tmp_path, capsys):
    scenario = write(tmp_path, TOY, "toy.yaml")
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert twin_main(["run", str(scenario), "--out", str(blocker / "sub")]) == 1
    assert capsys.readouterr().err == (
        f"RecordingError: cannot write the recording {blocker}/sub/toy-0.mcap: Not a directory "
        f"({blocker}/sub)\n"
    )


def wait_for_twin_code(pid: int, timeout_s: float = 60.0) -> None:
    """Until the process has loaded numpy (the verbs' imports): its twin code is running, past
    Python's own start-up, which no program can guard."""
    maps = Path(f"/proc/{pid}/maps")
    if not maps.exists():
        pytest.skip("needs /proc to see the process start")
    deadline = time.monotonic() + timeout_s
    while "_multiarray_umath" not in maps.read_text():
        assert time.monotonic() < deadline
        time.sleep(0.005)


@pytest.mark.parametrize("delay_s", [0.0, 0.3, 1.0, 2.0])
def test_ctrl_c_at_any_moment_of_a_run_is_no_traceback(built_fmus, tmp_path, delay_s):
    """A real SIGINT to a real ``twin run`` while it imports the verbs, loads the scenario,
    builds and loads the FMUs, or steps. The run is paced to real time (13.7 s simulated), so
    that a fast machine is still stepping when the latest of the signals lands."""
    paced = SCENARIO.read_text(encoding="utf-8").replace("../fmus/", f"{ROOT}/fmus/")
    scenario = tmp_path / "gelatin-6dof-smc.yaml"
    scenario.write_text(paced + "realtime: {factor: 1.0}\n", encoding="utf-8")
    proc = subprocess.Popen(
        [sys.executable, "-m", "twin", "run", str(scenario), "--out", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    wait_for_twin_code(proc.pid)
    time.sleep(delay_s)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert "Traceback" not in err and "Exception ignored" not in err, err
    if proc.returncode in (130, -signal.SIGINT):
        # -SIGINT: CPython ends itself by the signal when the interrupt landed in exec()'d code
        # (dataclasses make their methods so), even though the twin handled it
        assert err.splitlines()[-1] == "interrupted"
    else:  # interrupted while stepping: an aborted run, its recording finished
        assert proc.returncode == 2, (proc.returncode, out, err)
        assert "status     aborted: interrupted (Ctrl-C)" in out
        recording = open_recording(tmp_path / "gelatin-6dof-smc-1.mcap")
        assert recording.complete
        assert recording.metadata[RESULT_METADATA]["reason"] == "interrupted (Ctrl-C)"


def test_a_ctrl_c_that_a_c_extension_swallowed_still_stops_the_run(tmp_path, capsys, monkeypatch):
    """lxml's module initialisation swallows the KeyboardInterrupt of a Ctrl-C that lands while
    fmpy imports it; the run must stop all the same, at its first step."""
    import twin.cli

    monkeypatch.setattr(twin.cli, "_interrupted", False)
    with contextlib.suppress(KeyboardInterrupt):  # what the C extension does with it
        twin.cli._latch_interrupt(signal.SIGINT, None)
    scenario = write(tmp_path, TOY, "toy.yaml")
    assert twin_main(["run", str(scenario), "--out", str(tmp_path)]) == 2
    out = capsys.readouterr().out
    assert "status     aborted: interrupted (Ctrl-C)" in out
    assert open_recording(tmp_path / "toy-0.mcap").complete


def test_two_sweeps_on_one_out_folder_one_waits_its_turn(tmp_path, capsys):
    write(tmp_path, TOY.replace("20 s", "50 ms"), "toy.yaml")
    campaign = write(tmp_path, "scenario: toy.yaml\nseeds: [1, 2]\nrecord: false\n", "c.yaml")
    out = tmp_path / "out"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from pathlib import Path\n"
            "from twin.campaigns.outlock import hold_out_dir\n"
            f"with hold_out_dir(Path({str(out)!r})):\n"
            "    print('held', flush=True); sys.stdin.read()",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline() == "held\n"
        assert twin_main(["sweep", str(campaign), "--out", str(out)]) == 1
        assert capsys.readouterr().err == (
            f"OutDirBusy: {out} is in use by another twin sweep (pid {holder.pid}); wait for it "
            "to finish or use another --out\n"
        )
        assert not (out / "progress.jsonl").exists()
    finally:
        holder.communicate("")
    assert twin_main(["sweep", str(campaign), "--out", str(out), "--jobs", "1"]) == 0
    assert "2 runs (2 run now, 0 resumed), 0 failed" in capsys.readouterr().out


def test_a_component_that_never_started_does_not_hide_the_first_error(tmp_path, capsys):
    """The run fails at initialisation; the components after the failing one never start, and
    their metrics (which assume a start) must not replace the first error."""
    scenario = write(
        tmp_path,
        """\
        name: fails-to-start
        duration: 1 s
        components:
          counter: {class: "toys:CountsOnlyOnceStarted", period: 1 ms}
          device: {class: "toys:RefusesToStart", period: 1 ms}
          later: {class: "toys:CountsOnlyOnceStarted", period: 1 ms}
        """,
        "fails.yaml",
    )
    assert twin_main(["run", str(scenario), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "refuses: its device is not connected" in err, err
    assert "AttributeError" not in err and "Traceback" not in err, err
