"""A 3D dam break: the column of cases/dam_break.py spanning a tank 0.5 L wide, to T = 6."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from dam_break import main as _main


def main(argv: list[str] | None = None) -> dict:
    return _main(argv, dim=3)


if __name__ == "__main__":
    main(sys.argv[1:])
