#!/usr/bin/env bash
# The machine's own floor for real-time runs (BENCHMARKS.md §4.6): a process that does nothing
# but sleep to a 5 ms schedule under SCHED_FIFO (as `muv run --rt-priority` puts the physics),
# for SECONDS, counting how late it wakes — no muv, no shared memory, no other process of ours.
# Stalls it sees are the machine's (the hypervisor's, the kernel's) and bound what any run can
# reach; the steal time the kernel accounts over the same seconds is printed beside it.
#   SECONDS_=60 PERIOD_MS=5 scripts/jitter-floor.sh      (root, for SCHED_FIFO)
# It runs no muv and reads no report: the sleeper is the measurement, and a shell cannot sleep to
# a 5 ms schedule under SCHED_FIFO and time its wake-ups without its own forks drowning them, so
# it stays a Python program (a real-time run's own jitter is `muv report --runtime`'s).
set -euo pipefail
command -v python3 >/dev/null || { echo "jitter-floor: needs python3"; exit 1; }
exec python3 - "${SECONDS_:-60}" "${PERIOD_MS:-5}" <<'EOF'
import os, sys, time
seconds, period = float(sys.argv[1]), float(sys.argv[2]) / 1e3
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    policy = "SCHED_FIFO 10"
except PermissionError:
    policy = "SCHED_OTHER (not root)"
def steal():
    with open("/proc/stat") as f:
        return int(f.readline().split()[8])  # cpu  user nice system idle iowait irq softirq steal
hz = os.sysconf("SC_CLK_TCK")
s0, start = steal(), time.monotonic()
late, n = [], int(seconds / period)
for k in range(1, n + 1):
    due = start + k * period
    now = time.monotonic()
    if due > now:
        time.sleep(due - now)
    late.append((time.monotonic() - due) * 1e6)
s1 = steal()
late.sort()
over = lambda us: sum(1 for x in late if x > us)
print(f"policy {policy}; {n} wake-ups every {period * 1e3:.0f} ms over {seconds:.0f} s")
print(f"lateness µs: p50 {late[n // 2]:.0f}, p99 {late[int(n * 0.99)]:.0f}, max {late[-1]:.0f}")
print(f"wake-ups later than 1 ms: {over(1000)}, than 5 ms: {over(5000)}, than 10 ms: {over(10000)}")
print(f"steal time over the run: {(s1 - s0) / hz * 1e3:.0f} ms (all CPUs)")
EOF
