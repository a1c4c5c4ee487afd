"""Start-up benchmarks: the CPU time of fresh processes, as ratios to the import floor.

The floor is what any pmcal process pays before pmcal does anything: a fresh interpreter
importing numpy, sympy and pluggy (pmcal's plugin records are sympy expressions, its plugin
manager is pluggy). Each entry runs a fresh interpreter a few times and keeps the lowest CPU
time (user + system, from ``resource.getrusage(RUSAGE_CHILDREN)``), so the machine's other load
matters little. ``ratio = floor / cost``: above 1 the command is cheaper than the floor, below 1
it costs ``1 / ratio`` floors.
"""

from __future__ import annotations

import resource
import subprocess
import sys

__all__ = ["bench_startup", "child_cpu"]

_FLOOR = "import numpy, sympy, pluggy"


def child_cpu(argv: list[str], repeats: int = 3) -> float:
    """The lowest CPU time (s, user + system) of ``repeats`` runs of a command in a fresh process."""
    best = float("inf")
    for _ in range(max(1, repeats)):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        best = min(best, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime))
    return best


def bench_startup(quick: bool = False) -> list[dict]:
    """``import pmcal``, its whole public API, ``pmcal list`` and ``pmcal info planar-5r`` against the floor.

    Returns
    -------
    list of dict
        One entry ``{name, baseline, ratio, detail}`` per command.
    """
    py = sys.executable
    repeats = 2 if quick else 5
    floor = child_cpu([py, "-c", _FLOOR], repeats)
    commands = [
        ("start-up: import pmcal", [py, "-c", "import pmcal"]),
        ("start-up: import pmcal and resolve its whole public API",
         [py, "-c", "import pmcal\nfor n in pmcal.__all__: getattr(pmcal, n)"]),
        ("start-up: pmcal list", [py, "-m", "pmcal", "list"]),
        ("start-up: pmcal info planar-5r", [py, "-m", "pmcal", "info", "planar-5r"]),
    ]
    out = []
    for name, argv in commands:
        cost = child_cpu(argv, repeats)
        detail = (f"CPU time of a fresh process, best of {repeats}: {cost * 1e3:.0f} ms against {floor * 1e3:.0f} ms "
                  f"for `python -c \"{_FLOOR}\"` (the floor); cost / floor = {cost / floor:.2f}")
        out.append({"name": name, "baseline": "a fresh `import numpy, sympy, pluggy`", "ratio": floor / cost,
                    "detail": detail})
    return out
