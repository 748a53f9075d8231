"""
What the CLWPO paper reports, for comparison: Table 1, task names and the time-to-target thresholds.

Table 1 gives the average episode steps over the first 1K and 2K training episodes, mean ± std over
seeds. Fewer steps is better on pistonball (the ball reaches the left wall sooner) and pursuit (all
evaders caught sooner), more is better on cooperative pong (the ball is kept in play longer).
"""

# Tasks in the paper's order, then the package's other tasks.
TASK_ORDER = ("cooperative_pong", "pistonball_5", "pistonball_6", "pursuit", "pistonball")
TASK_NAMES = {
    "cooperative_pong": "Cooperative Pong",
    "pistonball_5": "Pistonball 5agents",
    "pistonball_6": "Pistonball 6agents",
    "pursuit": "Pursuit",
    "pistonball": "Pistonball 20agents",
}
HIGHER_IS_BETTER = frozenset({"cooperative_pong"})

# The paper's algorithms, in its column order.
PAPER_ALGOS = ("clwpo", "mappo", "masac", "mamba")

# mark (episodes) -> task -> algorithm -> (mean, std); std None where the paper prints a bare number.
PAPER_TABLE1: dict[int, dict[str, dict[str, tuple[float, float | None]]]] = {
    1000: {
        "cooperative_pong": {"clwpo": (68.66, 10.73), "mappo": (59.05, 4.82), "masac": (59.24, 7.01), "mamba": (58.15, 10.34)},
        "pistonball_5": {"clwpo": (42.47, 17.37), "mappo": (79.57, 6.78), "masac": (54.16, 9.59), "mamba": (62.78, 30.90)},
        "pistonball_6": {"clwpo": (55.93, 22.75), "mappo": (93.45, 5.37), "masac": (82.96, 29.90), "mamba": (85.61, 15.07)},
        "pursuit": dict.fromkeys(PAPER_ALGOS, (500.0, None)),
    },
    2000: {
        "cooperative_pong": {"clwpo": (68.32, 12.96), "mappo": (61.03, 10.87), "masac": (60.44, 8.81), "mamba": (61.30, 7.15)},
        "pistonball_5": {"clwpo": (31.00, 4.52), "mappo": (83.61, 8.37), "masac": (49.33, 20.98), "mamba": (65.87, 28.15)},
        "pistonball_6": {"clwpo": (50.16, 18.46), "mappo": (101.78, 4.01), "masac": (68.59, 13.93), "mamba": (91.90, 16.82)},
        "pursuit": dict.fromkeys(PAPER_ALGOS, (500.0, None)),
    },
}

# Time-to-target: the mean episode steps over a window of episodes reaching these values. Pistonball:
# the paper's CLWPO result at 2K episodes on pistonball_5 (31.00); cooperative pong: 100 steps.
DEFAULT_TARGETS = {"pistonball_5": 31.0, "pistonball_6": 31.0, "pistonball": 31.0, "cooperative_pong": 100.0}
TARGET_WINDOW = 50


def task_label(task: str, steps_direction: bool = True) -> str:
    """``"Cooperative Pong (↑)"``: the paper's name, with the better direction of episode steps for tables."""
    name = TASK_NAMES.get(task, task)
    if not steps_direction:
        return name
    return f"{name} ({'↑' if task in HIGHER_IS_BETTER else '↓'})"


def task_sort_key(task: str) -> tuple[int, str]:
    """Paper order first, other tasks after, by name."""
    return (TASK_ORDER.index(task) if task in TASK_ORDER else len(TASK_ORDER), task)
