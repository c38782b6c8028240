"""Issue 8 benchmarks: the LCM servo-board link on loopback.

1. Round-trip latency of one command/status exchange between two processes over UDP multicast
   (the real message types, encoded and decoded on both sides; the peer answers at once).
2. Sustained rate in lock-step mode: ``coopft servo`` + ``coopft simulate`` with ``hardware: true``,
   fault-free default scenario, 10 s simulated, vs the same diagram in one process.

Run: ``make bench`` or ``.venv/bin/python benchmarks/bench_lcm.py [--exchanges 2000] [--seconds 10]``.
Needs the loopback multicast route (``ip route add 239.0.0.0/8 dev lo``, see .ci/run).
"""

import argparse
import json
import os
import platform
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

COOPFT = [sys.executable, "-m", "coopft_drake"]
GROUP = "239.255.76.67"


def echo(url: str, count: int) -> None:
    """The peer: answers each command with a status (6 joints) at once, ``count`` times."""
    from pydrake.lcm import DrakeLcm

    from coopft_drake.hardware.lcmtypes import servo_command_t
    from coopft_drake.hardware.messages import decode_command, make_status

    lcm = DrakeLcm(url)
    done = [0]
    zeros = np.zeros(6)

    def on_command(data):
        c = decode_command(servo_command_t.decode(data), 6)
        lcm.Publish("BENCH_STATUS", make_status(c.time, c.seq, c.seq, zeros, zeros, zeros, c.brake).encode())
        done[0] += 1

    lcm.Subscribe("BENCH_COMMAND", on_command)
    lcm.Publish("BENCH_READY", b"1")
    deadline = time.perf_counter() + 120
    while done[0] < count and time.perf_counter() < deadline:
        lcm.HandleSubscriptions(100)


def round_trip(url: str, exchanges: int) -> list:
    """Seconds per command -> status exchange, one at a time."""
    from pydrake.lcm import DrakeLcm

    from coopft_drake.hardware.lcmtypes import servo_status_t
    from coopft_drake.hardware.messages import decode_status, make_command

    lcm = DrakeLcm(url)
    got = {"seq": -1, "ready": False}
    lcm.Subscribe("BENCH_STATUS", lambda d: got.update(seq=decode_status(servo_status_t.decode(d), 6).seq))
    lcm.Subscribe("BENCH_READY", lambda d: got.update(ready=True))
    warmup = 50
    peer = subprocess.Popen([sys.executable, __file__, "--echo", url, "--exchanges", str(exchanges + warmup)])
    try:
        deadline = time.perf_counter() + 60
        while not got["ready"] and time.perf_counter() < deadline:
            lcm.HandleSubscriptions(100)
        tau, brake = np.linspace(-1, 1, 6), np.zeros(6)
        times = []
        for k in range(exchanges + warmup):
            t0 = time.perf_counter()
            lcm.Publish("BENCH_COMMAND", make_command(k * 0.05, k, tau, brake).encode())
            while got["seq"] != k:
                if time.perf_counter() - t0 > 5:
                    raise RuntimeError(f"no answer to exchange {k}")
                lcm.HandleSubscriptions(10)
            if k >= warmup:
                times.append(time.perf_counter() - t0)
        return times
    finally:
        peer.wait(timeout=30)


def lockstep_rate(url: str, seconds: float) -> dict:
    """The two-process lock-step run (fault-free default scenario)."""
    sets = ["--set", f"duration: {seconds}", "--set", "faults: []"]
    with tempfile.TemporaryDirectory() as tmp:
        board = subprocess.Popen(
            [*COOPFT, "servo", "--lcm-url", url, *sets], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        ctrl = subprocess.run(
            [
                *COOPFT,
                "simulate",
                "--set",
                "hardware: true",
                "--set",
                f"lcm_url: '{url}'",
                *sets,
                "--out",
                tmp,
                "--no-progress",
            ],
            capture_output=True,
            text=True,
            timeout=600,
        )
        board.wait(timeout=60)
        if ctrl.returncode != 0:
            raise RuntimeError(ctrl.stderr)
        s = json.loads((Path(tmp) / "summary.json").read_text())
    wall = s["link"]["loop_wall_time"]
    return {"ticks": s["link"]["ticks"], "loop_wall": wall, "ticks_per_s": s["link"]["ticks"] / wall, "rt": seconds / wall}


def in_process_rate(seconds: float) -> float:
    from pydrake.systems.analysis import Simulator

    from coopft_drake.scenario import load_scenario
    from coopft_drake.simulation.diagram import build_diagram

    built = build_diagram(load_scenario(overrides=[f"duration: {seconds}"]))
    sim = Simulator(built.diagram)
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(seconds)
    return seconds / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--exchanges", type=int, default=2000)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--echo", metavar="URL", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.echo:
        echo(args.echo, args.exchanges)
        return
    url = f"udpm://{GROUP}:{random.randint(20000, 60000)}?ttl=0"
    print(f"python {platform.python_version()}, {os.cpu_count()} cores, {platform.machine()}, {url}")
    times = np.array(round_trip(url, args.exchanges)) * 1e6
    print(
        f"round trip over {len(times)} exchanges: median {np.median(times):.0f} us, p99 {np.percentile(times, 99):.0f} us,"
        f" min {times.min():.0f} us, max {times.max():.0f} us"
    )
    r = lockstep_rate(url, args.seconds)
    rate = in_process_rate(args.seconds)
    print(
        f"lock-step, two processes, {args.seconds:g} s simulated: {r['ticks']} ticks in {r['loop_wall']:.2f} s ="
        f" {r['ticks_per_s']:.0f} ticks/s, {r['rt']:.1f}x realtime; same diagram in one process: {rate:.1f}x realtime"
    )


if __name__ == "__main__":
    main()
