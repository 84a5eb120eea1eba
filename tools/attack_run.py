"""Issue 15's attack on a gelatin-6dof-smc steer: run it with ``tests/attack_bus.py`` attacking
its bus from 0.5 s of sim time on, and print what got through.

The attacker is a process of its own with plain zenoh that knows the run's endpoint and id (and
learns the sim time from what it hears): as the user ``nobody`` when this runs as root
(``--as nobody``, the issue's attacker), else as this user without the run's password, or
with it (``--as insider``). It forges 40 future-stamped controller commands, replies, ticks, a
stop and, with ``--abort``, error replies. Prints one JSON line: the run's status and targeting
error, the controller commands recorded and how many of them were forged, the drop counters,
and the attacker's report.

    python tools/attack_run.py [--services thread] [--as nobody|user|insider] [--abort]

To reproduce the issue on the bus before its fix, run this file with that revision's twin
first on the path (``git archive 9a8d7fc | tar -x -C /tmp/old``, then
``PYTHONPATH=/tmp/old python tools/attack_run.py --no-stop``; without ``--no-stop`` the forged
stop ends the old run at once).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import attack_bus  # noqa: E402

try:
    from twin.recording.reader import open_recording
    from twin.runner.run import Runner, RunOptions
    from twin.scenario.load import load_scenario
except ImportError:  # a twin from before issue 18's restructure (the reproduction above)
    from twin.recording import open_recording  # type: ignore[no-redef]
    from twin.runner import Runner, RunOptions  # type: ignore[no-redef]
    from twin.scenario import load_scenario  # type: ignore[no-redef]

START_NS, BLOCK_NS = 500_000_000, 1_500_000_000


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--services", default="thread", choices=("thread", "process"))
    parser.add_argument("--as", dest="who", default="nobody", choices=("nobody", "user", "insider"))
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--abort", action="store_true", help="forge error replies too")
    parser.add_argument("--no-stop", action="store_true", help="forge no stop message")
    args = parser.parse_args(argv)
    prefix = [sys.executable]
    if args.who == "nobody":
        other, reason = attack_bus.as_another_user()
        if other is None:
            parser.error(f"--as nobody: {reason}")
        prefix = other
    attacker: list[subprocess.Popen[str]] = []
    reports: list[str] = []

    def attack(t_ns: int, runner: Runner) -> None:
        if t_ns >= START_NS and not attacker:
            bus = runner.master.bus
            command = [*prefix, attack_bus.__file__, bus.endpoint, "--run", runner.run_id]
            command += ["--t-ns", str(BLOCK_NS)]
            command += ["--abort"] * args.abort + ["--no-stop"] * args.no_stop
            if args.who == "insider":
                command += ["--user", "twin", "--password-env", bus.security.password_env]
            attacker.append(subprocess.Popen(command, stdout=subprocess.PIPE, text=True))
        elif t_ns >= BLOCK_NS and attacker and not reports:
            out, _ = attacker[0].communicate(timeout=60)
            reports.append(out.strip().splitlines()[-1])

    scenario = load_scenario(ROOT / "scenarios" / "gelatin-6dof-smc.yaml", seed=args.seed)
    with tempfile.TemporaryDirectory() as out:
        options = RunOptions(services=args.services, out_dir=Path(out))
        result = Runner(scenario, options, attack).run()
        for process in attacker:
            if process.poll() is None:
                out_text, _ = process.communicate(timeout=60)
                reports.append(out_text.strip().splitlines()[-1])
        commands = [
            data
            for _, _, data in open_recording(result.mcap).decoded_messages(["controller/command"])
        ]
    forged = [c for c in commands if c["insertion_speed_mm_per_s"] == attack_bus.FORGED_MM_PER_S]
    print(
        json.dumps(
            {
                "status": result.status,
                "reason": result.reason,
                "targeting_error_mm": result.targeting_error_mm,
                "commands_recorded": len(commands),
                "forged_commands_recorded": len(forged),
                "dropped": {k: v for k, v in result.metrics.items() if "rejected" in k},
                "attacker": json.loads(reports[0]) if reports else None,
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
