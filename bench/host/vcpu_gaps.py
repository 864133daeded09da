#!/usr/bin/env python3
"""How much time the machine takes from a thread that never sleeps (run as root).

A SCHED_FIFO thread pinned to one CPU reads CLOCK_MONOTONIC in a tight loop and records every
jump longer than a threshold: time it was not running although nothing of the guest could
preempt it (interrupts, the hypervisor). It spins in bursts of 0.5 s with 0.5 s of sleep between
them, below the kernel's RT throttle, and prints the jumps, their spacing, and the CPU's steal
and local-timer interrupts over the same time (/proc/stat, /proc/interrupts).

  python3 bench/host/vcpu_gaps.py --cpu 1 --seconds 10 --threshold-us 500
  taskset -c 0 sh -c 'while :; do :; done' &   # the other CPU busy, then the same again

docs/benchmarks.md, "Stalls, the catch-up window and auto's lead", has what it measured here.
"""
import argparse
import collections
import os
import statistics
import time


def steal_ms(cpu):
    for line in open("/proc/stat"):
        if line.startswith(f"cpu{cpu} "):
            return int(line.split()[8]) * 10  # USER_HZ = 100
    return 0


def local_timer_interrupts(cpu):
    for line in open("/proc/interrupts"):
        if line.split(":")[0].strip() == "LOC":
            return int(line.split()[1 + cpu])
    return 0


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cpu", type=int, default=1)
    p.add_argument("--seconds", type=float, default=10.0, help="spinning time in all")
    p.add_argument("--threshold-us", type=float, default=500.0)
    p.add_argument("--fifo", type=int, default=10, help="SCHED_FIFO priority")
    a = p.parse_args()
    os.sched_setaffinity(0, {a.cpu})
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(a.fifo))
    now, clock = time.clock_gettime_ns, time.CLOCK_MONOTONIC
    threshold = int(a.threshold_us * 1e3)
    at, gaps = [], []
    steal0, loc0 = steal_ms(a.cpu), local_timer_interrupts(a.cpu)
    spun = 0.0
    while spun < a.seconds:
        burst = min(0.5, a.seconds - spun)
        end = now(clock) + int(burst * 1e9)
        last = now(clock)
        while last < end:
            t = now(clock)
            if t - last > threshold:
                at.append(last)
                gaps.append(t - last)
            last = t
        spun += burst
        if spun < a.seconds:
            time.sleep(0.5)
    steal, loc = steal_ms(a.cpu) - steal0, local_timer_interrupts(a.cpu) - loc0
    print(f"cpu {a.cpu}: {a.seconds:g} s spun, {len(gaps)} jumps > {a.threshold_us:g} us, "
          f"{sum(gaps) / 1e6:.1f} ms in all; steal {steal} ms; local timer interrupts {loc} "
          f"(over the bursts and the sleeps between them)")
    if gaps:
        largest = ", ".join(f"{g / 1e6:.2f}" for g in sorted(gaps, reverse=True)[:10])
        print(f"  median {statistics.median(gaps) / 1e3:.1f} us; largest (ms): {largest}")
    spacing = [b - a for a, b in zip(at, at[1:]) if b - a < 0.5e9]
    if spacing:
        common = collections.Counter(round(s / 1e6, 1) for s in spacing).most_common(6)
        print(f"  spacing median {statistics.median(spacing) / 1e6:.3f} ms; most common (ms, count): {common}")


if __name__ == "__main__":
    main()
