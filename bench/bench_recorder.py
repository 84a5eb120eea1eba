"""Write (and read back) throughput of twin.recording.recorder for small JSON messages; prints
msgs/s."""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from twin.core.component import PortSpec
from twin.core.messages import encode_value, port_schema
from twin.recording.reader import open_recording
from twin.recording.recorder import Recorder


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--messages", type=int, default=100_000)
    parser.add_argument("--channels", type=int, default=8)
    parser.add_argument("--flush-interval-s", type=float, default=1.0)
    parser.add_argument(
        "--encode", action="store_true", help="encode each value in the loop (encode_value)"
    )
    args = parser.parse_args()

    port = PortSpec("tip2em", ("x_mm", "y_mm", "z_mm", "qx", "qy", "qz", "qw"), "Pose")
    rng = np.random.default_rng(0)
    values = [rng.normal(size=7) for _ in range(1000)]
    payloads = [encode_value(port, i, v) for i, v in enumerate(values)]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        start = time.perf_counter()
        with Recorder(path, flush_interval_s=args.flush_interval_s) as recorder:
            ids = [
                recorder.add_channel(f"c{i}/tip2em", "twin.Pose", port_schema(port))
                for i in range(args.channels)
            ]
            for n in range(args.messages):
                t_ns = n * 1_000_000
                payload = (
                    encode_value(port, t_ns, values[n % 1000])
                    if args.encode
                    else payloads[n % 1000]
                )
                recorder.write(ids[n % len(ids)], t_ns, payload)
        write_s = time.perf_counter() - start
        size = path.stat().st_size
        start = time.perf_counter()
        count = sum(1 for _ in open_recording(path).messages())
        read_s = time.perf_counter() - start
    print(
        f"write: {args.messages} msgs in {write_s:.3f} s = {args.messages / write_s:,.0f} msgs/s "
        f"({len(payloads[0])} B payloads, {args.channels} channels, "
        f"flush every {args.flush_interval_s} s, {'with' if args.encode else 'without'} encoding, "
        f"file {size / 1e6:.2f} MB)"
    )
    print(f"read:  {count} msgs in {read_s:.3f} s = {count / read_s:,.0f} msgs/s")


if __name__ == "__main__":
    main()
