"""Serial protocol benchmark: codec speed, pty throughput, bytes and line use of a 100 Hz loop.

Run: ``.venv/bin/python benchmarks/bench_protocol.py`` (about a minute). Every figure is printed
next to a baseline measured in the same run:

1. encode + decode time per frame (SETPOINT and TELEMETRY) against ``struct`` alone (the floor),
   ``pickle`` and ``json`` of the same fields;
2. set-point -> telemetry round trips per second through the pty against the simulated device
   (wire time on at 115200 baud and effectively off at 10 Mbaud), against a bare pty echo
   between two processes (the floor of any protocol over a pty);
3. bytes per set-point and the measured line use of a 100 Hz loop at 115200 baud, against a
   JSON-lines protocol carrying the same fields.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import statistics
import struct
import subprocess
import sys
import textwrap
import time
import tty
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ballplate.cpu import describe  # noqa: E402
from ballplate.firmware_protocol import codec  # noqa: E402
from ballplate.firmware_protocol.client import LinkConfig, ServoLink  # noqa: E402
from ballplate.simulated.device_sim import start_device_sim  # noqa: E402


def _per_call_us(fn, n: int) -> float:
    best = float("inf")
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t) / n * 1e6)
    return best


def bench_codec() -> list[str]:
    lines = []
    sp = codec.Setpoint(1234, -500, 123456789)
    tel = codec.Telemetry(2, 7, 4, 0xDEADBEEF, 123456, 987654, 1234, -500, 1, 2, 0, 40)
    for name, msg in (("SETPOINT", sp), ("TELEMETRY", tel)):
        dec = codec.StreamDecoder()
        fields = {f.name: getattr(msg, f.name) for f in dataclasses.fields(msg)}
        values = tuple(v for v in fields.values() if v is not None)  # two-servo layout
        st = struct.Struct(msg.FORMAT)

        def ours(msg=msg, dec=dec) -> None:
            dec.feed(codec.encode_frame(msg, 7))

        def raw_struct(st=st, values=values) -> None:
            st.unpack(st.pack(*values))

        def pkl(fields=fields) -> None:
            pickle.loads(pickle.dumps(fields))

        def js(fields=fields) -> None:
            json.loads(json.dumps(fields).encode())

        n = 20000
        t_ours = _per_call_us(ours, n)
        t_struct = _per_call_us(raw_struct, n)
        t_pickle = _per_call_us(pkl, n)
        t_json = _per_call_us(js, n)
        lines.append(f"codec {name}: encode+decode {t_ours:.2f} us/frame (COBS+CRC+dataclass); "
                     f"struct only {t_struct:.2f} us ({t_ours / t_struct:.1f}x ours/struct), "
                     f"pickle {t_pickle:.2f} us ({t_pickle / t_ours:.2f}x pickle/ours), "
                     f"json {t_json:.2f} us ({t_json / t_ours:.2f}x json/ours)")
    return lines


_ECHO = textwrap.dedent("""
    import os, sys
    fd = os.open(sys.argv[1], os.O_RDWR | os.O_NOCTTY)
    while True:
        data = os.read(fd, 4096)
        if not data:
            break
        os.write(fd, data)
""")


def bench_pty_echo(n: int = 3000) -> float:
    """Round trips/s of a 14-byte message through a bare pty to an echo process and back."""
    master, slave = os.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    path = os.ttyname(slave)
    proc = subprocess.Popen([sys.executable, "-c", _ECHO, path])
    msg = bytes(range(1, 15))
    try:
        for _ in range(50):  # warm up
            os.write(master, msg)
            got = b""
            while len(got) < len(msg):
                got += os.read(master, 4096)
        t = time.perf_counter()
        for _ in range(n):
            os.write(master, msg)
            got = b""
            while len(got) < len(msg):
                got += os.read(master, 4096)
        return n / (time.perf_counter() - t)
    finally:
        proc.kill()
        proc.wait()
        os.close(master)
        os.close(slave)


def bench_link_round_trips(baudrate: int, seconds: float = 5.0) -> tuple[float, list[float]]:
    """Set-point -> telemetry round trips/s through ServoLink and the simulated device."""
    handle = start_device_sim(baudrate=baudrate, physics=False)
    try:
        with ServoLink(handle.device_path, config=LinkConfig(watchdog_ms=1000)) as link:
            link.arm()
            rtts: list[float] = []
            count = 0
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                link.send(1.0 + (count % 100) * 0.1, -1.0)
                count += 1
                give_up = time.monotonic() + 0.1
                while time.monotonic() < give_up:  # spin until the answer to this set-point
                    s = link.read()
                    if s is not None and s.fresh and s.telemetry.last_seq == link.last_setpoint_seq:
                        if s.rtt_s is not None:
                            rtts.append(s.rtt_s)
                        break
            return len(rtts) / seconds, rtts
    finally:
        handle.stop()


def bench_line_use(seconds: float = 5.0) -> tuple[dict[str, float], list[float]]:
    """Bytes each way of a 100 Hz loop at 115200 baud, measured at the host."""
    handle = start_device_sim(baudrate=115200, physics=False)
    try:
        with ServoLink(handle.device_path, config=LinkConfig(watchdog_ms=500)) as link:
            link.arm()
            sent0, recv0, n0 = link.stats.bytes_sent, link.stats.bytes_received, 0
            link.stats.rtt_s.clear()
            period = 0.01
            next_t = time.monotonic()
            end = next_t + seconds
            while next_t < end:
                link.send(5.0, -5.0)
                n0 += 1
                next_t += period
                while time.monotonic() < next_t:
                    link.read()
                    time.sleep(0.0005)
            sent = link.stats.bytes_sent - sent0
            recv = link.stats.bytes_received - recv0
            rtts = list(link.stats.rtt_s)
            stalls = link.stats.write_stalls
    finally:
        handle.stop()
    capacity = 115200 / 10 * seconds  # bytes each way
    return {"setpoints": n0, "write_stalls": stalls, "bytes_per_setpoint": sent / n0,
            "bytes_back_per_setpoint": recv / n0, "host_to_device_use": sent / capacity,
            "device_to_host_use": recv / capacity}, rtts


def _pct(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


def _use(frame_bytes: int, rate_hz: float = 100.0, baud: float = 115200.0) -> float:
    return frame_bytes * 10 * rate_hz / baud * 100


def main() -> int:
    print(describe())  # the CPU these figures come from
    print("== codec ==")
    for line in bench_codec():
        print(line)

    print("== round trips through the pty ==")
    echo = bench_pty_echo()
    print(f"bare pty echo (14 bytes, two processes): {echo:.0f} round trips/s (floor)")
    for baud in (115200, 10_000_000):
        rate, rtts = bench_link_round_trips(baud)
        print(f"ServoLink <-> device sim at {baud} baud: {rate:.0f} set-point->telemetry round "
              f"trips/s (bare pty echo is {echo / rate:.0f}x faster), RTT p50 "
              f"{statistics.median(rtts) * 1e3:.2f} ms, p99 {_pct(rtts, 0.99) * 1e3:.2f} ms")
    wire_ms = (14 + 34) * 10 / 115200 * 1e3
    print(f"  (wire time of a 14-byte set-point + 34-byte telemetry at 115200 baud: "
          f"{wire_ms:.2f} ms, i.e. at most {1e3 / wire_ms:.0f} round trips/s)")

    print("== 100 Hz loop at 115200 baud ==")
    use, rtts = bench_line_use()
    sp_wire = len(codec.encode_frame(codec.Setpoint(0, 0, 0), 0))
    tel_wire = len(codec.encode_frame(codec.Telemetry(*[0] * 12), 0))
    js = (json.dumps({"type": "setpoint", "seq": 255, "servo1_deg": -45.0, "servo2_deg": 12.34,
                      "host_time_us": 4294967295}) + "\n").encode()
    js_tel = (json.dumps({"state": "armed", "last_seq": 255, "fault_bits": 4,
                          "boot_id": 4294967295, "echo_host_time_us": 4294967295,
                          "device_time_us": 4294967295, "servo1_deg": -45.0,
                          "servo2_deg": 12.34, "rx_bad_frames": 0, "rejected_setpoints": 0,
                          "watchdog_trips": 0, "rx_frames_ok": 65535}) + "\n").encode()
    print(f"bytes per set-point: {sp_wire} on the wire (measured {use['bytes_per_setpoint']:.2f}"
          f", {use['write_stalls']} write stalls); JSON line with the same "
          f"fields: {len(js)} ({len(js) / sp_wire:.1f}x)")
    print(f"bytes per telemetry: {tel_wire}; JSON line: {len(js_tel)} "
          f"({len(js_tel) / tel_wire:.1f}x)")
    print(f"line use at 100 Hz, measured over {use['setpoints']} set-points: host->device "
          f"{use['host_to_device_use'] * 100:.1f} %, device->host "
          f"{use['device_to_host_use'] * 100:.1f} % (JSON would need "
          f"{_use(len(js)):.1f} % and {_use(len(js_tel)):.1f} %)")
    if rtts:
        print(f"RTT in the 100 Hz loop: p50 {statistics.median(rtts) * 1e3:.2f} ms, "
              f"p99 {_pct(rtts, 0.99) * 1e3:.2f} ms over {len(rtts)} samples "
              "(includes up to 0.5 ms of the loop's polling sleep)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
