"""How long `scorecard --help` and a few group helps take, and which heavy modules they load.

    python benchmarks/cli_help.py            # median wall time of 7 runs each, in fresh interpreters

Each run is a new interpreter, so the figure is the import cost of the command tree plus typer's
help formatting. The loaded list names the heavy libraries that help pulled in (none expected).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

HEAVY = ("torch", "pymunk", "numba", "gymnasium", "scipy", "fastapi", "uvicorn", "pydantic", "numpy", "rich")
COMMANDS = (["--help"], ["serve", "--help"], ["sim", "--help"], ["train", "--help"])


def measure(args: list[str], runs: int = 7) -> tuple[float, float, list[str]]:
    code = (
        "import sys\nfrom scorecard.cli.main import main\n"
        f"sys.argv = ['scorecard', *{args!r}]\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        f"print(','.join(m for m in {HEAVY!r} if m in sys.modules), file=sys.stderr)"
    )
    times, loaded = [], []
    for _ in range(runs):
        start = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
        times.append(time.perf_counter() - start)
        loaded = [m for m in out.stderr.strip().splitlines()[-1].split(",") if m]
    return statistics.median(times), min(times), loaded


def main() -> None:
    for args in COMMANDS:
        median, fastest, loaded = measure(args)
        print(f"scorecard {' '.join(args)}: median {median:.2f} s (min {fastest:.2f}); loaded {loaded or 'none'}")


if __name__ == "__main__":
    main()
