#!/usr/bin/env python3
"""How long a SCHED_FIFO reader on one CPU takes to wake for a pipe write from the other CPU
(run as root): the writer (SCHED_FIFO, the other CPU) writes its CLOCK_MONOTONIC stamp every
period, the reader reports stamp → its own read, without the transport of xneck.

  python3 bench/host/cross_cpu_wakeup.py --reader-cpu 1 --count 3000 --period-ms 1
  taskset -c 1 sh -c 'while :; do :; done' &   # a hog on the reader's CPU, then the same again

docs/benchmarks.md, "Stalls, the catch-up window and auto's lead", has what it measured here.
"""
import argparse
import os
import struct
import time


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--reader-cpu", type=int, default=1, choices=[0, 1], help="the writer runs on the other")
    p.add_argument("--count", type=int, default=3000)
    p.add_argument("--period-ms", type=float, default=1.0)
    p.add_argument("--fifo", type=int, default=50)
    a = p.parse_args()
    clock = time.CLOCK_MONOTONIC
    r, w = os.pipe()
    if os.fork() == 0:
        os.sched_setaffinity(0, {a.reader_cpu})
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(a.fifo))
        os.close(w)
        late = []
        for _ in range(a.count):
            sent = struct.unpack("q", os.read(r, 8))[0]
            late.append(time.clock_gettime_ns(clock) - sent)
        late.sort()
        q = lambda f: late[min(len(late) - 1, int(f * len(late)))] / 1e3
        print(f"{a.count} wake-ups on CPU {a.reader_cpu}: p50 {q(0.5):.1f} us, p99 {q(0.99):.1f} us, "
              f"p99.9 {q(0.999):.1f} us, max {late[-1] / 1e3:.1f} us; over 1 ms: "
              f"{sum(1 for x in late if x > 1e6)}")
        os._exit(0)
    os.sched_setaffinity(0, {1 - a.reader_cpu})
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(a.fifo))
    os.close(r)
    for _ in range(a.count):
        time.sleep(a.period_ms * 1e-3)
        os.write(w, struct.pack("q", time.clock_gettime_ns(clock)))
    os.wait()


if __name__ == "__main__":
    main()
