"""What the machine gives this process: the one count of usable CPUs (the MPC's threads, the
sweep's workers and the re-render's jobs are each sized from it), and the cores the other
processes leave free now (:class:`FreeCores`: the particle kernels' helper threads)."""

from __future__ import annotations

import os
import time


def usable_cpus() -> int:
    """The CPUs this process may run on: its affinity mask where the system has one (Linux:
    a container's or ``taskset``'s limit), else the machine's count; at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # no affinity mask (macOS, Windows)
        return os.cpu_count() or 1


def _busy_and_total_ticks(cpus: set[int]) -> tuple[int, int] | None:
    """(busy, total) clock ticks of the CPUs ``cpus`` since boot, from /proc/stat (Linux);
    None where it cannot be read. Busy is all but idle and iowait."""
    try:
        with open("/proc/stat") as stat:
            lines = stat.read().splitlines()
    except OSError:
        return None
    busy = total = 0
    for line in lines:
        name, _, rest = line.partition(" ")
        if not (name.startswith("cpu") and name[3:].isdigit() and int(name[3:]) in cpus):
            continue
        ticks = [int(x) for x in rest.split()[:8]]   # user nice system idle iowait irq ...
        total += sum(ticks)
        busy += sum(ticks) - ticks[3] - ticks[4]
    return (busy, total) if total else None


class FreeCores:
    """How many of this process's CPUs the other processes leave free, measured: over the
    last interval of at least ``interval_s``, the CPUs' busy time (/proc/stat) less this
    process's own (all its threads), as cores, taken from :func:`usable_cpus`, less the one
    this process's main thread runs on. :meth:`helpers` turns that into how many helper
    threads a parallel kernel may start now: one per free core (``most`` at most), so a
    loaded machine gets none and loses nothing to them.

    Before the first interval has passed, and where /proc/stat is not there (not Linux), the
    1-minute load average stands for the other processes' busy cores."""

    def __init__(self, interval_s: float = 0.5) -> None:
        self._clock, self._cpu_clock = time.monotonic, time.process_time
        self.interval_s = interval_s
        self.cpus = usable_cpus()
        try:
            self._set = set(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            self._set = set(range(os.cpu_count() or 1))
        self._mark = self._sample()
        self.free = self._from_load_average()

    def _sample(self) -> tuple[float, float, tuple[int, int] | None]:
        return self._clock(), self._cpu_clock(), _busy_and_total_ticks(self._set)

    def _from_load_average(self) -> float:
        try:
            others = max(0.0, os.getloadavg()[0] - 1.0)
        except (AttributeError, OSError):
            others = 0.0
        return max(0.0, self.cpus - 1.0 - others)

    def update(self) -> float:
        """The free cores (see the class), measured again if ``interval_s`` has passed."""
        now = self._sample()
        wall_s = now[0] - self._mark[0]
        if wall_s < self.interval_s:
            return self.free
        ticks, before = now[2], self._mark[2]
        if ticks is None or before is None or ticks[1] <= before[1]:
            self.free = self._from_load_average()
        else:
            busy_cores = len(self._set) * (ticks[0] - before[0]) / (ticks[1] - before[1])
            own_cores = (now[1] - self._mark[1]) / wall_s
            others = max(0.0, busy_cores - own_cores)
            self.free = max(0.0, self.cpus - 1.0 - others)
        self._mark = now
        return self.free

    def helpers(self, most: int) -> int:
        """Helper threads to start now: the free cores rounded (half a core or more counts
        as one), at most ``most``."""
        return max(0, min(most, int(self.update() + 0.5)))
