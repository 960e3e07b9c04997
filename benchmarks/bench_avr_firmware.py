"""The firmware's own figures, measured on the ELF running on a simulated ATmega328P (simavr).

1. Size: flash and RAM of the build, against the budget (16 KB flash, 1 KB RAM).
2. Simulation speed: simulated seconds per wall second, unthrottled, against real time (1.0);
   and, throttled to real time under a 100 Hz set-point stream, the fraction of wall time the
   simulation needs (its headroom is the inverse).
3. Set-point to pulse: from the end of the last byte of a SETPOINT (the moment the firmware can
   read it) to the new OCR1x value (the firmware's own latency), and to the first pulse of the
   new width on the pin (adds the wait for the next 20 ms PWM frame), against the wire time of
   the set-point and the PWM frame.
4. Throughput: set-points back to back at the full line rate with telemetry on set-point
   switched off: bytes per second the firmware takes without losing a frame, against the line's
   capacity (baud / 10).
5. Worst main-loop pass (pin 13 high time) in each of those runs.

Run: ``.venv/bin/python benchmarks/bench_avr_firmware.py`` (~40 s; needs the AVR toolchain and
simavr). Times in MCU cycles (1/16 µs), so the machine's load changes only the speed figures.
"""

from __future__ import annotations

import json
import os
import random
import statistics
import subprocess
import sys
import time

from ballplate.cpu import describe
from ballplate.firmware_protocol import codec
from ballplate.firmware_protocol.codec import DEFAULT_BAUDRATE
from ballplate.simulated.avr import (
    MCU_HZ,
    AvrMcu,
    build_firmware,
    missing_tools,
)


class Bench:
    """An AvrMcu in measure mode with a host-side sequence counter and decoder."""

    def __init__(self) -> None:
        self.build = build_firmware()
        self.mcu = AvrMcu(self.build, measure=True)
        self.decoder = codec.StreamDecoder()
        self.seq = 0
        self.events: list = []
        self.frames: list[codec.Message] = []

    def send(self, message: codec.Message, lead_zero: bool = True) -> None:
        self.seq = (self.seq + 1) & 0xFF
        self.mcu.send((b"\x00" if lead_zero else b"") + codec.encode_frame(message, self.seq))

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for e in self.mcu.events():
                self.events.append(e)
                if e.kind == "U":
                    self.frames += [f.message for f in self.decoder.feed(e.data)]
            time.sleep(0.001)

    def last(self, kind: type) -> codec.Message | None:
        found = [m for m in self.frames if isinstance(m, kind)]
        return found[-1] if found else None

    def handshake(self, telemetry_on_setpoint: bool = True) -> None:
        self.pump(0.3)
        self.send(codec.Hello(codec.PROTOCOL_MAJOR, 0, 7))
        self.pump(0.1)
        reply = self.last(codec.HelloReply)
        assert reply is not None, "no HELLO_REPLY from the firmware"
        if not telemetry_on_setpoint:
            self.send(codec.SetConfig(codec.ConfigKey.TELEMETRY_ON_SETPOINT, 0))
            self.pump(0.05)
        # slew limit 65535 °/s: a set-point is reached in the first tick after it
        self.send(codec.Arm(5000, 65535, -4500, 4500, -4500, 4500, 0, 0, reply.boot_id))
        self.pump(0.1)

    def worst_loop_us(self, since: int = 0) -> float:
        return max((e.worst_loop_us for e in self.events[since:] if e.kind == "T"),
                   default=float("nan"))

    def close(self) -> None:
        self.mcu.close()


def size_figures(build_dir: str) -> dict[str, int]:
    out = subprocess.run(["avr-size", "-A", os.path.join(build_dir, "ballplate.elf")],
                         capture_output=True, text=True, check=True).stdout
    sec = {line.split()[0]: int(line.split()[1]) for line in out.splitlines()
           if line.startswith(".") and len(line.split()) >= 2}
    return {"flash": sec.get(".text", 0) + sec.get(".data", 0),
            "ram": sec.get(".data", 0) + sec.get(".bss", 0)}


def free_run_speed(harness: str, elf: str, seconds: float = 20.0) -> dict[str, float]:
    out = subprocess.run([harness, "-s", str(seconds), elf], capture_output=True, text=True,
                         check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def setpoint_to_pulse(b: Bench, n: int = 60) -> dict[str, list[float]]:
    """Alternate the target of servo 1 between two angles, one set-point every 37 ms (not a
    multiple of the 20 ms frame, so the phase against the PWM frame varies)."""
    rng = random.Random(1)
    firmware_us, pulse_us = [], []
    for i in range(n):
        start = len(b.events)
        cdeg = 1500 + 100 * (i % 2) + rng.randrange(50)  # every target differs from the last
        b.send(codec.Setpoint(cdeg, 0, i), lead_zero=False)
        b.pump(0.037)
        ev = b.events[start:]
        d = [e for e in ev if e.kind == "D"]
        if not d:
            continue
        t_last = d[-1].cycle
        want_ticks = round(3000 + cdeg * 2000 / 9000)  # 1000 us per 90 degrees, 0.5 us ticks
        ocr = [e for e in ev if e.kind == "O" and e.channel == 0 and e.cycle >= t_last
               and e.ocr == want_ticks - 1]
        pulses = [e for e in ev if e.kind == "P" and e.channel == 0 and e.cycle >= t_last
                  and abs(e.width_us - want_ticks * 0.5) < 0.3]
        if ocr:
            firmware_us.append((ocr[0].cycle - t_last) * 1e6 / MCU_HZ)
        if pulses:
            pulse_us.append((pulses[0].cycle - t_last) * 1e6 / MCU_HZ)
    return {"firmware_us": firmware_us, "pulse_us": pulse_us}


def throughput(b: Bench, seconds: float = 2.0) -> dict[str, float]:
    """Set-points back to back, as fast as the line takes them."""
    before = b.last(codec.Telemetry)
    frame_len = len(codec.encode_frame(codec.Setpoint(0, 0, 0), 0))
    per_s = DEFAULT_BAUDRATE / 10 / frame_len
    n = int(per_s * seconds)
    burst = b"".join(codec.encode_frame(codec.Setpoint(100 * (i % 20), 0, i), i & 0xFF)
                     for i in range(n))
    start = len(b.events)
    # 4 KB ahead, then topped up to stay ahead (the harness's line queue holds 8 KB): the line
    # never idles and the queue never overflows, however late this process is woken
    ahead, sent, t0 = 4000, 0, time.monotonic()
    while sent < len(burst):
        due = min(len(burst), ahead + int((time.monotonic() - t0) * DEFAULT_BAUDRATE / 10))
        if due > sent:
            b.mcu.send(burst[sent:due])
            sent = due
        b.pump(0.005)
    b.pump(0.3)
    # telemetry on set-point is off: ask for the counters with a period of 5 ms meanwhile
    b.send(codec.Ping(1))
    b.pump(0.1)
    after = b.last(codec.Telemetry)
    assert before is not None and after is not None
    ok = (after.rx_frames_ok - before.rx_frames_ok) & 0xFFFF
    bad = (after.rx_bad_frames - before.rx_bad_frames) & 0xFFFF
    d = [e.cycle for e in b.events[start:] if e.kind == "D"]
    span_s = (d[-1] - d[0]) / MCU_HZ if len(d) > 1 else float("nan")
    t = [e for e in b.events[start:] if e.kind == "T" and d[0] <= e.cycle <= d[-1]]
    work = (t[-1].loop_busy_s - t[0].loop_busy_s) / (t[-1].t_s - t[0].t_s) if len(t) > 1 \
        else float("nan")
    return {"sent": n, "accepted": ok - 1, "bad": bad, "bytes": n * frame_len,
            "bytes_per_s": (len(d) - 1) * frame_len / span_s if len(d) > 1 else float("nan"),
            "worst_loop_us": b.worst_loop_us(start), "cpu_fraction": work}


def stream_100hz(b: Bench, seconds: float = 3.0) -> dict[str, float]:
    start = len(b.events)
    t_end = time.monotonic() + seconds
    i = 0
    while time.monotonic() < t_end:
        b.send(codec.Setpoint(300 * ((i // 10) % 5), -200, i), lead_zero=False)
        b.pump(0.01)
        i += 1
    t = [e for e in b.events[start:] if e.kind == "T"]
    busy = sum(e.busy_s for e in t[-1:]) - sum(e.busy_s for e in t[:1])
    wall = t[-1].wall_s - t[0].wall_s if len(t) > 1 else float("nan")
    return {"busy_fraction": busy / wall if wall else float("nan"),
            "slip_s": t[-1].slip_s if t else float("nan"), "worst_loop_us": b.worst_loop_us(start)}


def _pct(v: list[float], q: float) -> float:
    return sorted(v)[min(len(v) - 1, int(q * len(v)))] if v else float("nan")


def main() -> int:
    reason = missing_tools()
    if reason:
        print(f"bench_avr_firmware: {reason}", file=sys.stderr)
        return 2
    print(describe())  # the CPU these figures come from
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} "
          f"(1/5/15 min), {os.cpu_count()} cores")
    b = Bench()
    try:
        size = size_figures(str(b.build.build_dir))
        print("== size ==")
        print(f"flash {size['flash']} B of 16384 ({size['flash'] / 16384:.2f} of the budget), "
              f"RAM {size['ram']} B of 1024 ({size['ram'] / 1024:.2f}) static")
        speed = free_run_speed(str(b.build.harness), str(b.build.elf))
        print("== simulation speed ==")
        print(f"unthrottled, firmware idle: {speed['speed_x_real_time']:.1f} simulated s per "
              f"wall s (real time = 1.0: ratio {speed['speed_x_real_time']:.1f}x)")
        b.handshake()
        s = stream_100hz(b)
        print(f"throttled to real time, 100 Hz set-points: the simulation needs "
              f"{s['busy_fraction']:.3f} of the wall time (headroom "
              f"{1 / s['busy_fraction']:.1f}x), slipped {s['slip_s']:.3f} s; worst main-loop "
              f"pass {s['worst_loop_us']:.0f} us")
        lat = setpoint_to_pulse(b)
        wire_us = len(codec.encode_frame(codec.Setpoint(0, 0, 0), 0)) * 10 / DEFAULT_BAUDRATE * 1e6
        print(f"== set-point to pulse ({len(lat['pulse_us'])} set-points, "
              f"{DEFAULT_BAUDRATE} baud) ==")
        f, p = lat["firmware_us"], lat["pulse_us"]
        print(f"last byte -> OCR1A written: median {statistics.median(f):.0f} us, "
              f"p99 {_pct(f, 0.99):.0f} us, max {max(f):.0f} us "
              f"(wire time of the set-point {wire_us:.0f} us: ratio "
              f"{statistics.median(f) / wire_us:.2f})")
        print(f"last byte -> first pulse of the new width ends: median "
              f"{statistics.median(p) / 1000:.2f} ms, p99 {_pct(p, 0.99) / 1000:.2f} ms, max "
              f"{max(p) / 1000:.2f} ms (PWM frame 20 ms: ratio "
              f"{statistics.median(p) / 20000:.2f})")
        b2 = Bench()
        try:
            b2.handshake(telemetry_on_setpoint=False)
            t = throughput(b2)
        finally:
            b2.close()
        cap = DEFAULT_BAUDRATE / 10
        print("== throughput (telemetry on set-point off) ==")
        print(f"{t['sent']} set-points back to back: {t['accepted']} accepted, {t['bad']} bad; "
              f"{t['bytes_per_s']:.0f} B/s taken (line capacity {cap:.0f} B/s: ratio "
              f"{t['bytes_per_s'] / cap:.2f}); worst main-loop pass {t['worst_loop_us']:.0f} us")
        print(f"the main loop worked {t['cpu_fraction']:.2f} of the MCU's time meanwhile: it "
              f"would keep up with {t['bytes_per_s'] / t['cpu_fraction']:.0f} B/s of set-points "
              f"({t['bytes_per_s'] / t['cpu_fraction'] / cap:.1f}x the line)")
    finally:
        b.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
