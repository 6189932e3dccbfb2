"""A 3D tank at rest under gravity (the 3D path end to end), as cases/hydrostatic.py."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hydrostatic import main as _main


def main(argv: list[str] | None = None) -> dict:
    return _main(argv, dim=3)


if __name__ == "__main__":
    main(sys.argv[1:])
