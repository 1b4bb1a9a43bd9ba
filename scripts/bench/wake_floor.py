#!/usr/bin/env python3
"""The machine's wake-up floor: a loop sleeping to 240 Hz absolute deadlines for 30 s
(the figure issue 17 compares the sim's tick with). Prints how late each wake-up came
(median, p99, worst) and how many came more than half a period late (a gap at a
subscriber). Usage: python3 scripts/bench/wake_floor.py [seconds]"""
import sys
import time

seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 30.0
dt = 1 / 240
n = int(seconds / dt)
t0 = time.perf_counter()
late = []
for k in range(1, n + 1):
    deadline = t0 + k * dt
    wait = deadline - time.perf_counter()
    if wait > 0:
        time.sleep(wait)
    late.append(time.perf_counter() - deadline)
late.sort()
print(
    "periods %d, late p50 %.3f ms, p99 %.3f ms, max %.3f ms; more than half a period late: %d"
    % (
        n,
        late[n // 2] * 1e3,
        late[int(n * 0.99)] * 1e3,
        late[-1] * 1e3,
        sum(1 for x in late if x > dt / 2),
    )
)
