"""The second twin (examples/dc_motor): a DC motor speed loop on the framework alone.

Its FMU is built from the example's own folder with the twin's shared scaffold, the scenario
runs through its phases (spin-up, then a load once settled), is recorded, and re-simulates with
the controller swapped; and none of it imports the needle system. Figures are pinned with a
margin over their spread across seeds 1-5 (PI: settling 20 ms, overshoot 9.2-12.1 %, load dip
4.27-4.74 rad/s; PID: settling 34-35 ms).
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from twin.fmu.build import build_all
from twin.recording.reader import open_recording

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "dc_motor"


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    sys.path.insert(0, str(EXAMPLE))
    try:
        spec = importlib.util.spec_from_file_location("dc_demo", EXAMPLE / "demo.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        yield module.run_demo(tmp_path_factory.mktemp("dc"), seed=1)
    finally:
        sys.path.remove(str(EXAMPLE))


def test_the_motor_fmu_builds_from_the_example_folder_with_the_shared_scaffold(tmp_path):
    (built,) = build_all(EXAMPLE / "fmus", out_dir=tmp_path)
    assert built.name == "dcmotor" and built.path == tmp_path / "dcmotor.fmu"
    names = zipfile.ZipFile(built.path).namelist()
    assert "sources/fmu_dcmotor.c" in names and "sources/fmi2_common.c" in names


def test_the_speed_loop_settles_then_rejects_the_load(demo):
    recorded, _ = demo
    m = recorded.metrics
    assert recorded.status == "completed"
    assert m["monitor.settling_time_s"] == pytest.approx(0.020, abs=0.005)
    assert 7.0 < m["monitor.overshoot_pct"] < 14.0
    assert 3.5 < m["monitor.load_dip_rad_per_s"] < 5.5
    assert m["monitor.steady_error_rad_per_s"] < 1.0
    recording = open_recording(recorded.mcap)
    phases = [(t, json.loads(p)["phase"]) for _, t, p in recording.messages(["runner/phase"])]
    assert [name for _, name in phases] == ["spin_up", "loaded"]
    assert 0.05 < phases[1][0] / 1e9 < 0.15  # the load starts once settled, not at a fixed time
    assert {"motor/shaft", "encoder/speed", "controller/command"} <= set(recording.topics)


def test_the_recording_resimulates_with_the_controller_swapped(demo):
    recorded, swapped = demo
    assert swapped.swaps[0].class_path == "dcmotor.controllers:PidController"
    assert not swapped.identical and swapped.new_messages == swapped.recorded_messages
    settle = float(swapped.new_result["monitor.settling_time_s"])
    assert settle == pytest.approx(0.035, abs=0.006)
    assert settle > recorded.metrics["monitor.settling_time_s"]


def test_the_example_imports_nothing_of_the_needle_system(tmp_path):
    code = (
        "import sys; sys.argv = ['demo', '--out', sys.argv[1]]\n"
        "import runpy\n"
        "try:\n"
        f"    runpy.run_path({str(EXAMPLE / 'demo.py')!r}, run_name='__main__')\n"
        "except SystemExit as exc:\n"
        "    assert not exc.code, exc.code\n"
        "needle = sorted(m for m in sys.modules if m.split('.')[0] == 'components')\n"
        "print('needle modules:', needle)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    assert "needle modules: []" in result.stdout
    assert "re-simulated" in result.stdout
